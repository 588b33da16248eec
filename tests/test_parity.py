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
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import pytest
import sympy as sp
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from idapbc_cli import lmi as lmi_mod
from idapbc_cli import points as pts
from idapbc_cli import writers as wr
from idapbc_cli.check import CheckOptions, check_system
from idapbc_cli.errors import UsageError
from idapbc_cli.model import build_system
from idapbc_cli.spec import parse_spec

sw = importlib.import_module("idapbc_cli.sweep")  # the module; idapbc_cli.sweep is ip.sweep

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


def _on_the_axis(a: float | None, b: float, eigenvalues: tuple[complex, ...], rtol: float) -> bool:
    """Both largest real parts within ``rtol`` |eigenvalues| of zero."""
    scale = max(1.0, max(abs(z) for z in eigenvalues))
    return a is not None and abs(a) <= rtol * scale and abs(b) <= rtol * scale


def _near_singular(res: object) -> bool:
    """The given gains' C(k) has min eig within 1e-9 of its largest eigenvalue (a boundary)."""
    import numpy as np

    from idapbc_cli.exact import to_numpy

    cm = res.matrices  # type: ignore[attr-defined]
    C = to_numpy(cm.beta) + sum(v * to_numpy(cm.alpha[g]) for g, v in res.given_gains.items())  # type: ignore[attr-defined]
    ev = np.linalg.eigvalsh((C + C.T) / 2)
    return bool(abs(ev[0]) <= 1e-9 * max(1.0, float(np.max(np.abs(ev)))))


def _compare(d: Design) -> None:
    spec = parse_spec(d.yaml, "<drawn>")
    src = pts.GridPoints([pts.parse_grid(g) for g in d.grids])
    fixed = dict(d.fixed_gains)
    params = {nm for nm, _, _ in spec.parameters}
    idx, vals = next(src.chunks((0, 1), 10))
    first = {k: float(v[0]) for k, v in vals.items()}
    try:
        model = sw.prepare(spec, src.names, gains=fixed, linearize=True, first_point=first)
        rows = wr.as_rows(sw.evaluate(model, idx, vals))
    except UsageError as exc:
        sweep_error: str | None = exc.message
    else:
        sweep_error = None
    refused = 0
    for k in range(len(idx)):
        over = {nm: _exact(vals[nm][k]) for nm in src.names if nm in params}
        gains = {**fixed, **{nm: _exact(vals[nm][k]) for nm in src.names if nm not in params}}
        try:
            res = check_system(build_system(spec, over), CheckOptions(set=over, gains=gains))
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
        lin = res.linearization
        if lin is not None and row["linearization"] != lin.verdict.value:
            # The sweep has only the float A_cl: inside its band sqrt(eps) |A| of zero it is
            # never hurwitz (marginal, or unstable at 50 digits on the rounded matrix), while
            # check decides the exact A_cl. The sweep may be more cautious, never less.
            assert row["linearization"] != "hurwitz", (row, lin)
            assert _on_the_axis(row["max_re"], lin.max_real_part, lin.eigenvalues, 1e-6), (row, lin)
            assert row["verdict"] != "pass" or res.verdict.value == "pass", (row, res.reason)
        elif res.given_gains is not None and _near_singular(res):
            # C(k) > 0 decided exactly by check, within REL_TOL of singular in floats.
            pass
        else:
            assert (row["verdict"], row["reason"]) == (res.verdict.value, code), (d.yaml, row, res.reason)
            if lin is not None:
                assert row["linearization"] == lin.verdict.value
        if failed is not None:
            continue
        assert row.get("case") == res.case
        if res.rho is not None:
            assert _close(row["rho"], res.rho, max(1.0, abs(res.rho))), (row["rho"], res.rho)
        for g, b in res.bounds.items():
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
