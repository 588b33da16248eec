"""Parity property: at every point, ``sweep`` (float core, N = chunk) and ``check`` agree.

Hypothesis draws designs as YAML text, so both paths read the same system:
n = 2..4, m = 1..n-1, constant positive-definite M and M_d (L L^T + D with small
integers), a random G of full rank, V with trigonometric and polynomial terms
(scaled by a parameter s), linear invariants from the null space of
Gamma = G_perp M_d M^-1 (so that (6) holds, by construction and independently of
the tool), one shared or several gains, sometimes given gains, sometimes an
inexact factor exp(1) on the invariants (check's tolerance route), sometimes an
LMI that gives no verified answer.  Agreement: verdict, reason code, case, rho,
bounds and max real part (1e-9 relative).  The explicit examples are the three
branches where check and sweep used to diverge.

The same property holds for the corrected law (``check --correct`` against
``sweep --correct``): verdict, reason, C, bounds and max real part.  For n - m >= 2
the generator sometimes takes M_d = c M, so that X = Jg M^-1 M_d G_perp^T =
c G_perp Hess V G_perp^T is symmetric and a C exists; otherwise X is generally
not symmetric and no C exists (both keep the paper's design).

Where check decides exactly a C(k) > 0 whose smallest eigenvalue is within
1e-11 of its scale (floats, with their tolerance 1e-12, may call it singular) and
where the linearization sits in the float band of zero, only what floats can
decide is compared: the sweep is never more permissive than check.  Every other
point is compared in full; the counts are printed at the end of the run
(tests/conftest.py, ``PARITY``).
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from idapbc_cli.analysis import lmi as lmi_mod
from idapbc_cli.analysis.check import CheckOptions, check_system
from idapbc_cli.base.errors import UsageError
from idapbc_cli.model.spec import parse_spec
from idapbc_cli.model.system import build_system
from idapbc_cli.sweeps import points as pts
from idapbc_cli.sweeps import writers as wr
from idapbc_cli.sweeps.prepare import spot_statuses

sw = importlib.import_module("idapbc_cli.sweeps.run")  # the module; idapbc_cli.sweeps.run is ip.sweep

DATA = Path(__file__).resolve().parent / "data"


@dataclass(frozen=True)
class Design:
    """A drawn design: YAML text, the sweep grid and the fixed gains."""

    yaml: str
    grids: tuple[str, ...]
    fixed_gains: tuple[tuple[str, str], ...]
    lmi_inconclusive: bool = False


def _mat(rows: list[list[object]]) -> str:
    return "[" + ", ".join("[" + ", ".join(f'"{e}"' for e in r) + "]" for r in rows) + "]"


@st.composite
def designs(draw: st.DrawFn) -> Design:
    n = draw(st.integers(2, 4))
    m = draw(st.integers(1, n - 1))
    small = st.integers(-2, 2)

    def pd() -> sp.Matrix:
        L = sp.Matrix(n, n, lambda i, j: draw(small))
        return L * L.T + sp.diag(*[draw(st.integers(1, 3)) for _ in range(n)])

    M, Md = pd(), pd()
    if n - m >= 2 and draw(st.booleans()):
        # X = Jg M^-1 M_d G_perp^T = c G_perp Hess V G_perp^T is symmetric: a C exists.
        Md = draw(st.integers(1, 3)) * M
    G = sp.Matrix(n, m, lambda i, j: draw(small))
    assume(G.rank() == m)
    Gp = sp.Matrix.hstack(*G.T.nullspace()).T  # (n - m) x n, G_perp G = 0
    Gamma = Gp * Md * M.inv()
    basis = Gamma.nullspace()  # m vectors: grad z with Gamma grad z = 0
    assert len(basis) == m
    count = draw(st.integers(1, m))
    ws = []
    for _ in range(count):
        c = [draw(small) for _ in range(m)]
        assume(any(c))
        w = sum((ci * b for ci, b in zip(c, basis, strict=True)), sp.zeros(n, 1))
        den = sp.ilcm(*[sp.fraction(sp.nsimplify(e))[1] for e in w])
        ints = [int(e * den) for e in w]
        gcd = math.gcd(*ints) or 1
        ws.append([v // gcd for v in ints])
    assume(all(any(w) for w in ws))
    shared = count == 1 or draw(st.booleans())
    gains = ["k"] * count if shared else [f"k{i + 1}" for i in range(count)]
    inexact = draw(st.booleans())
    q = [f"q{i + 1}" for i in range(n)]
    factor = "exp(1)*" if inexact else ""
    invs = []
    for w, g in zip(ws, gains, strict=True):
        lin = " + ".join(f"({wi})*{qi}" for wi, qi in zip(w, q, strict=True) if wi) or "0"
        invs.append(f'  - {{expr: "{factor}({lin})", gain: {g}}}')
    terms = []
    for i in range(n):
        c = draw(st.integers(-3, 3))
        if c:
            terms.append(f"({c})*cos({q[i]})")
    for i in range(n):
        for j in range(i, n):
            d = draw(st.integers(-2, 2))
            if d:
                terms.append(f"({d})*{q[i]}*{q[j]}")
    if draw(st.booleans()):
        terms.append(f"({draw(st.integers(-3, 3))})*cos({q[0]} + {q[1]})")
    if draw(st.booleans()):
        terms.append(f"{q[-1]}**4")
    V = "s*(" + (" + ".join(terms) or "0") + ")"
    yaml = "\n".join([
        "name: drawn",
        f"coordinates: [{', '.join(q)}]",
        "parameters:",
        "  s: 1",
        f"M: {_mat(M.tolist())}",
        f'V: "{V}"',
        f"G: {_mat(G.tolist())}",
        f"Md: {_mat(Md.tolist())}",
        "invariants:",
        *invs,
        "equilibrium: {" + ", ".join(f"{qi}: 0" for qi in q) + "}",
        "",
    ])
    names = list(dict.fromkeys(gains))
    points = draw(st.integers(1, 2))
    if draw(st.booleans()):  # given gains: the first swept, the others fixed
        values = [draw(st.integers(1, 3000)) for _ in range(2)]
        first = names[0]
        grids: tuple[str, ...] = (f"{first}={values[0]}:{values[1]}:{points}",)
        fixed = tuple((g, str(draw(st.integers(1, 3000)))) for g in names[1:])
    else:
        grids, fixed = (f"s=1:2:{points}",), ()
    return Design(yaml, grids, fixed, lmi_inconclusive=len(names) > 1 and draw(st.booleans()))


def _inconclusive_lmi(*args: object, **kwargs: object) -> lmi_mod.LmiResult:
    return lmi_mod.LmiResult(
        outcome=lmi_mod.LmiOutcome.INCONCLUSIVE, objective=lmi_mod.Objective.MIN_GAIN,
        status="solver_error", solver="CLARABEL", gains=None, margin=1e-6,
        min_eig_verified=None, per_gain_infimum=None, reason="mocked: no verified answer",
    )


def _exact(x: float) -> str:
    fr = Fraction(float(x))
    return str(fr.numerator) if fr.denominator == 1 else f"{fr.numerator}/{fr.denominator}"


def _close(a: float | None, b: float | None, scale: float = 1.0) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9 * scale)


def _float_band(res: Any) -> float:
    """The sweep's float band of zero for the A_cl that ``res`` linearized: sqrt(eps) max(1, |A_cl|_F).

    docs/method.md, "Linearized closed loop": A_cl = [[0, M^-1], [-(M_d M^-1 H + D + G C),
    (P_G J2 - G Kv G^T) M_d^-1]], rebuilt here in numpy from the condition matrices and the
    linearization's gains and Kv (not with the package's builder).  |A_cl|_F can be far
    larger than its largest eigenvalue, so a band in eigenvalue units is too narrow.
    """
    cm, lin = res.matrices, res.linearization

    def f(X: Any) -> np.ndarray:
        return np.array(X.evalf(30).tolist(), dtype=float).reshape(X.shape)

    M, Md, G = f(cm.M), f(cm.Md), f(cm.G)
    n = M.shape[0]
    Minv, Mdinv = np.linalg.inv(M), np.linalg.inv(Md)
    H = sum((lin.gains[g] * f(cm.alpha[g]) for g in cm.gains), np.zeros((n, n)))
    Gp = f(cm.G_perp)
    D = Gp.T @ np.linalg.solve(Gp @ Gp.T, f(cm.Jg)) if Gp.shape[0] else np.zeros((n, n))
    stiff = Md @ Minv @ H + D + (G @ f(cm.C) if cm.C is not None else 0.0)
    PG = G @ np.linalg.solve(G.T @ G, G.T)
    J2 = f(cm.J2) if cm.J2 is not None else np.zeros((n, n))
    Kv = np.array(lin.Kv, dtype=float)
    A = np.block([[np.zeros((n, n)), Minv], [-stiff, (PG @ J2 - G @ Kv @ G.T) @ Mdinv]])
    return math.sqrt(float(np.finfo(float).eps)) * max(1.0, float(np.linalg.norm(A)))


def _in_the_float_band(a: float | None, res: Any) -> bool:
    """The sweep's and check's largest real parts both inside the sweep's float band of zero."""
    band = _float_band(res)
    return a is not None and abs(a) <= band and abs(res.linearization.max_real_part) <= band


def _float_ambiguous(res: object) -> bool:
    """check decided exactly that C(k) > 0, but its min eig is within 1e-11 of its scale.

    Floats decide C(k) > 0 with the tolerance 1e-12 (exact.REL_TOL) on rounded data, so
    there the sweep may call it singular (gains-violate) where check passes it on.  A C(k)
    that is exactly not positive definite (given_ok False) is decidable in floats too.
    """
    import numpy as np

    from idapbc_cli.base.exact import to_numpy

    if res.given_gains is None or res.given_ok is not True:  # type: ignore[attr-defined]
        return False
    cm = res.matrices  # type: ignore[attr-defined]
    C = to_numpy(cm.beta) + sum(v * to_numpy(cm.alpha[g]) for g, v in res.given_gains.items())  # type: ignore[attr-defined]
    ev = np.linalg.eigvalsh((C + C.T) / 2)
    return bool(abs(ev[0]) <= 1e-11 * max(1.0, float(np.max(np.abs(ev)))))


def _compare(d: Design, correct: bool = False) -> None:
    from conftest import PARITY

    spec = parse_spec(d.yaml, "<drawn>")
    src = pts.GridPoints([pts.parse_grid(g) for g in d.grids])
    fixed = dict(d.fixed_gains)
    params = {nm for nm, _, _ in spec.parameters}
    idx, vals = next(src.chunks((0, 1), 10))
    first = {k: float(v[0]) for k, v in vals.items()}
    mode = "corrected" if correct else "paper"
    try:
        model = sw.prepare(spec, src.names, gains=fixed, linearize=True, first_point=first, correct=correct)
        # The checks without a vectorized form run with sympy at every point (as with
        # --spot-checks at least the number of points), so that both decide them.
        spot = {int(ix): spot_statuses(model, {nm: float(v[j]) for nm, v in vals.items()}) for j, ix in enumerate(idx)}
        rows = wr.as_rows(sw.evaluate(model, idx, vals, spot))
    except UsageError as exc:
        sweep_error: str | None = exc.message
    else:
        sweep_error = None
    refused = 0
    for k in range(len(idx)):
        over = {nm: _exact(vals[nm][k]) for nm in src.names if nm in params}
        gains = {**fixed, **{nm: _exact(vals[nm][k]) for nm in src.names if nm not in params}}
        try:
            res = check_system(build_system(spec, over), CheckOptions(set=over, gains=gains, correct=correct))
        except UsageError:
            # check refuses this point (e.g. a gain that is not positive): sweep refuses the sweep.
            assert sweep_error is not None
            refused += 1
            continue
        if sweep_error is not None:
            continue
        row = rows[k]
        failed = next((c.id for c in res.checks if c.status.value == "fail"), None)
        code = f"model:{failed}" if res.reason_code == "model" else res.reason_code
        # The law whose figures decide: the corrected one where a C exists, else the paper's.
        a = res.correction
        fig = a.result if a is not None and a.result is not None else res
        if correct and failed is None:
            assert a is not None
            assert row["corrected"] is a.exists, (row, a.reason)
            if a.exists:
                Cf = a.correction.C_float()
                top = max(1.0, float(abs(Cf).max()))
                for (i, j), c in np.ndenumerate(Cf):
                    assert _close(row[f"C_{i + 1}_{j + 1}"], float(c), top), (row, Cf)
            PARITY[f"{mode}: {'C exists' if a.exists else 'no C'}, n - m = {res.n - res.m}"] += 1
        lin = fig.linearization
        if lin is not None and row["linearization"] != lin.verdict.value:
            # The sweep has only the float A_cl: inside its band sqrt(eps) |A| of zero it is
            # never hurwitz (marginal, or unstable at 50 digits on the rounded matrix), while
            # check decides the exact A_cl. The sweep may be more cautious, never less.
            assert row["linearization"] != "hurwitz", (row, lin)
            assert _in_the_float_band(row["max_re"], fig), (row, lin)
            assert row["verdict"] != "pass" or res.verdict.value == "pass", (row, res.reason)
            PARITY[f"{mode}: float band of A_cl, not more permissive"] += 1
        elif _float_ambiguous(fig):
            # C(k) > 0 exactly, within float tolerance of singular: the sweep may stop at
            # gains-violate; otherwise it decides what check decides.
            assert row["verdict"] != "pass" or res.verdict.value == "pass", (row, res.reason)
            if row["reason"] != "gains-violate":
                assert (row["verdict"], row["reason"]) == (res.verdict.value, code), (d.yaml, row, res.reason)
            PARITY[f"{mode}: C(k) within 1e-11 of singular, not more permissive"] += 1
        else:
            assert (row["verdict"], row["reason"]) == (res.verdict.value, code), (d.yaml, row, res.reason)
            if lin is not None:
                assert row["linearization"] == lin.verdict.value
            PARITY[f"{mode}: compared in full"] += 1
        if failed is not None:
            continue
        assert row.get("case") == fig.case
        if fig.rho is not None:
            assert _close(row["rho"], fig.rho, max(1.0, abs(fig.rho))), (row["rho"], fig.rho)
        for g, b in fig.bounds.items():
            assert _close(row[f"bound_{g}"], b.lower, max(1.0, abs(b.lower or 0.0))), (g, row, b)
        if lin is not None:
            scale = max(1.0, max(abs(z) for z in lin.eigenvalues))
            assert _close(row["max_re"], lin.max_real_part, scale), (row["max_re"], lin.max_real_part)
    # A sweep is refused only when check refuses some of its points.
    assert (sweep_error is not None) == (refused > 0), sweep_error


def _file(name: str) -> str:
    return (DATA / name).read_text()


@settings(max_examples=200, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(designs())
# The three branches where sweep and check used to diverge:
# 1. given gains and an LMI with no verified answer (the gains settle feasibility);
@example(Design(_file("../../systems/vtol.yaml"), ("k1=5:10:2",), (("k2", "10"),), True))
# 2. alpha_1 zero relative to alpha's scale, not in absolute terms;
@example(Design(_file("tiny_alpha1.yaml"), ("g=10:20:2",), (), False))
# 3. a swept gain that is not positive (both refuse);
@example(Design(_file("toy.yaml"), ("k=-5:5:3",), (), False))
# 4. a bound that is 0 exactly (cases A2, A3) but 2.7e-19 in floats: the float core used to
#    probe at k = 5.3e-19, not 1, and (since the sweep is never hurwitz in its float band)
#    disagreed with check's hurwitz at the probe k = 1.
@example(Design(
    'name: drawn\ncoordinates: [q1, q2]\nparameters:\n  s: 1\nM: [["2", "1"], ["1", "2"]]\n'
    'V: "s*((1)*q1*q1)"\nG: [["0"], ["1"]]\nMd: [["3", "1"], ["1", "2"]]\n'
    'invariants:\n  - {expr: "((1)*q1 + (5)*q2)", gain: k}\nequilibrium: {q1: 0, q2: 0}\n',
    ("s=1:2:1",), (), False,
))
def test_sweep_and_check_agree(d: Design) -> None:
    with pytest.MonkeyPatch.context() as mp:
        if d.lmi_inconclusive:
            mp.setattr(lmi_mod, "solve_lmi", _inconclusive_lmi)
        _compare(d)


#: n - m = 2 with M_d = 2 M: X = 2 G_perp Hess V G_perp^T is symmetric, so a C exists
#: (V = q1 q3 + q3^2 + 2 q1^2 couples the unactuated q1, q3 to each other).
_N4_SYMMETRIC_X = (
    'name: drawn\ncoordinates: [q1, q2, q3, q4]\nparameters:\n  s: 1\n'
    'M: [["2", "0", "1", "0"], ["0", "1", "0", "0"], ["1", "0", "2", "0"], ["0", "0", "0", "1"]]\n'
    'V: "s*((1)*q1*q3 + (1)*q3*q3 + (2)*q1*q1 + (1)*q2*q4)"\n'
    'G: [["0", "0"], ["1", "0"], ["0", "0"], ["0", "1"]]\n'
    'Md: [["4", "0", "2", "0"], ["0", "2", "0", "0"], ["2", "0", "4", "0"], ["0", "0", "0", "2"]]\n'
    'invariants:\n  - {expr: "((1)*q2)", gain: k1}\n  - {expr: "((1)*q4)", gain: k2}\n'
    'equilibrium: {q1: 0, q2: 0, q3: 0, q4: 0}\n'
)


@settings(max_examples=120, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(designs())
# n - m = 2 where X is symmetric (a C exists) and where it is not (the 4-DOF fixture: no C).
@example(Design(_N4_SYMMETRIC_X, ("s=1:2:2",), (), False))
@example(Design(_file("coupled_4dof_no_correction.yaml").replace("coordinates:", "parameters:\n  s: 1\ncoordinates:", 1),
                ("s=1:1:1",), (), False))
@example(Design(_file("../../systems/vtol.yaml"), ("k1=5:10:2",), (("k2", "10"),), True))
def test_corrected_sweep_and_check_agree(d: Design) -> None:
    with pytest.MonkeyPatch.context() as mp:
        if d.lmi_inconclusive:
            mp.setattr(lmi_mod, "solve_lmi", _inconclusive_lmi)
        _compare(d, correct=True)
