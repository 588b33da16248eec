"""The tool against the independent sympy oracle (tests/oracle.py), for every systems/ file.

The oracle shares no code with idapbc_cli: it reads the YAML itself and recomputes, from
M, V, G, M_d and the invariants, every figure the tool reports at q_d (docs/method.md). It also
reproduces the figures pinned in tests/test_systems.py and the systems/README.md table, so
those pins no longer rest on scripts outside the repository.

Compared here: check's matrices, feasibility, cases, rho, bounds, linearization and verdict
on systems/ and the valid designs of tests/data, and on parameter variants (--set);
sweep's per-point figures; A_cl against finite differences of simulate's nonlinear field.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import example, given
from hypothesis import strategies as st
from oracle import Oracle, build, cases_2x2, largest_root_bound
from test_systems import BETA, EXPECTED
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckResult, run_check
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
FILES = sorted(SYSTEMS.glob("*.yaml"))
DATA = Path(__file__).resolve().parent / "data"
# Hand-made designs in tests/data that pass every model check (several gains only with
# given gains: the oracle does not reproduce the LMI's probe).
FIXTURES = [
    DATA / f"{stem}.yaml"
    for stem in (
        "coupled_stable", "toy", "iwp_down", "iwp_vdn", "marginal_not_exact",
        "scan_interval", "nonorthogonal_gperp", "shared_gain", "kv_matrix",
    )
]
ALL = FILES + FIXTURES
runner = CliRunner()

_cache: dict[Path, tuple[Oracle, CheckResult]] = {}


def both(path: Path) -> tuple[Oracle, CheckResult]:
    if path not in _cache:
        _cache[path] = (build(path), run_check(path))
    return _cache[path]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_oracle_reproduces_the_pinned_figures(path: Path) -> None:
    # The figures of tests/test_systems.py, now derived in the repository.
    o = build(path)
    exp = EXPECTED[path.stem]
    assert (o.two_by_two.cases if o.two_by_two else []) == exp["cases"]
    if exp["rho"] is not None:
        assert o.two_by_two is not None and o.two_by_two.rho == exp["rho"]
    assert {g: str(b) for g, b in o.bounds.items()} == exp["bounds"]
    assert o.verdict() == exp["verdict"]
    if path.stem in BETA:
        assert o.beta == sp.Matrix(BETA[path.stem])


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_oracle_is_self_consistent(path: Path) -> None:
    # Two methods inside the oracle agree: the largest root of det(k alpha + beta) and the
    # null-space / Schur formula; and (15) per case wherever it applies.
    o = build(path)
    assert o.bounds == o.schur
    if o.two_by_two is not None:
        for case, b15 in o.two_by_two.bound15.items():
            if b15 is None:
                assert o.bounds[o.gains[0]] is None, case
            else:
                assert sp.Max(b15, 0) == o.bounds[o.gains[0]], case
    if not o.finsler:
        assert all(b is None for b in o.bounds.values())
        return
    lin = o.linearize()
    assert lin.hurwitz_exact == (lin.verdict == "hurwitz")


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_condition_matrices_match_the_oracle(path: Path) -> None:
    o, r = both(path)
    cm = r.matrices
    assert cm is not None
    assert cm.gains == o.gains
    for g in o.gains:
        assert cm.alpha[g] == o.alpha[g], g
    assert [sp.Matrix(v) for v in cm.grad_z] == o.grad_z
    assert cm.M == o.M and cm.Md == o.Md and cm.Md_inv == o.Md_inv
    assert cm.G == o.G
    if o.G_perp_given:  # otherwise any annihilator will do: D, J, beta do not depend on it
        assert cm.G_perp == o.G_perp
        assert cm.Jg == o.Jg
    assert cm.D == o.D
    assert cm.J == o.J
    assert cm.beta == o.beta
    assert cm.skew == o.skew
    assert r.eta_skew_norm == pytest.approx(o.skew_norm, rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_feasibility_cases_rho_and_bounds_match_the_oracle(path: Path) -> None:
    o, r = both(path)
    assert r.finsler is not None and r.finsler.feasible is o.finsler
    assert sorted(r.finsler.restricted_eigenvalues) == pytest.approx(o.finsler_eigs, rel=1e-9)
    if o.two_by_two is None:
        assert r.two_by_two is None and r.cases == []
    else:
        assert r.two_by_two is not None
        assert r.cases == o.two_by_two.cases
        assert r.two_by_two.rho == o.two_by_two.rho
        b15 = r.two_by_two.bound15
        if o.finsler:
            assert b15 is not None
            assert all(sp.Max(b15, 0) == sp.Max(v, 0) for v in o.two_by_two.bound15.values())
        else:
            assert b15 is None
    assert set(r.bounds) == set(o.gains)
    for g, b in o.bounds.items():
        tb = r.bounds[g]
        if b is None:
            assert tb.lower is None and r.feasible is False
            continue
        if b.is_Rational and path in FILES:
            assert tb.exact is not None and sp.Rational(tb.exact) == b, g
        if tb.exact is not None:
            assert sp.nsimplify(sp.sympify(tb.exact, rational=True)) == b, g
        assert tb.lower == pytest.approx(float(b), rel=1e-12, abs=0.0)


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_linearization_and_verdict_match_the_oracle(path: Path) -> None:
    o, r = both(path)
    if not o.finsler or (o.file_gains is not None and o.verdict() == "fail" and not _given_ok(o)):
        assert r.linearization is None and r.verdict.value == o.verdict() == "fail"
        return
    lin_o = o.linearize()
    lin = r.linearization
    assert lin is not None
    assert lin.gains == pytest.approx({g: float(v) for g, v in lin_o.gains.items()}, rel=1e-15)
    assert lin.verdict.value == lin_o.verdict
    if lin_o.verdict == "marginal":
        # Inside the zero band of docs/method.md (the tool reports the 50-digit value, e.g. 7.7e-51).
        assert abs(lin.max_real_part) <= 1e-25 * max(1.0, float(lin_o.A.norm()))
    else:
        assert lin.max_real_part == pytest.approx(lin_o.max_re, rel=1e-8)
    # Same spectrum (the tool's probe is the float nearest the oracle's exact one).
    rest = list(lin_o.roots)
    for z in lin.eigenvalues:
        w = min(rest, key=lambda v: abs(v - z))
        rest.remove(w)
        assert abs(z - w) <= 1e-8 * max(1.0, abs(w)), (z, w)
    assert r.verdict.value == o.verdict()
    assert (r.eta_skew_norm == 0) is o.eta_exact


def _given_ok(o: Oracle) -> bool:
    assert o.file_gains is not None
    C = o.condition(o.file_gains)
    return all(C[:i, :i].det() > 0 for i in range(1, o.n + 1))


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.stem)
def test_A_cl_matches_finite_differences_of_the_simulated_closed_loop(path: Path) -> None:
    # docs/method.md claims A_cl holds for any J2 linear in p and any M_d(q): check it on every
    # benchmark (Pendubot, cart-pole and ball-beam have M_d(q) and J2) against central
    # differences of simulate's nonlinear closed-loop field, which is written separately.
    from idapbc_cli.analysis.check import load_system
    from idapbc_cli.analysis.simulate import compile_field

    o = build(path)
    if not o.finsler:
        pytest.skip("no admissible gain, so no probe")
    gains = o.probe()
    field = compile_field(load_system(path), {g: float(v) for g, v in gains.items()})
    x0 = np.concatenate([field.qd, np.zeros(o.n)])
    assert np.abs(field.rhs(0.0, x0)).max() <= 1e-9
    A = np.array(o.A_cl(gains).evalf(30).tolist(), dtype=float)
    h = 1e-6
    cols = []
    for j in range(2 * o.n):
        e = np.zeros(2 * o.n)
        e[j] = h
        cols.append((field.rhs(0.0, x0 + e) - field.rhs(0.0, x0 - e)) / (2 * h))
    A_fd = np.column_stack(cols)
    assert np.linalg.norm(A_fd - A) <= 1e-7 * np.linalg.norm(A)


def _table_rows() -> dict[str, list[str]]:
    text = (SYSTEMS / "README.md").read_text()
    rows = {}
    for line in text.splitlines():
        m = re.match(r"\| \[(\w+)\]\(", line)
        if m:
            rows[m.group(1)] = [c.strip() for c in line.strip("|").split(" | ")]
    return rows


def _g3(x: float) -> str:
    return "0" if x == 0 else f"{x:.3g}"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_systems_readme_row_matches_the_oracle(path: Path) -> None:
    # systems/README.md: system | n | m | gains | case | rho | bound | LMI | linearization | verdict | claim
    o = build(path)
    row = _table_rows()[path.stem]
    assert row[1:4] == [str(o.n), str(o.m), ", ".join(o.gains)]
    assert row[4] == (", ".join(o.two_by_two.cases) if o.two_by_two else "-")
    if o.two_by_two is None:
        assert row[5] == "-"
    else:
        assert sp.Rational(row[5].split(" ≈ ")[0]) == o.two_by_two.rho
    got = {}
    for part in row[6].split("; "):
        m = re.fullmatch(r"(\w+) > ([0-9.]+)(?: \(= (\d+/\d+)\))?", part)
        assert m, part
        got[m.group(1)] = sp.Rational(m.group(3)) if m.group(3) else sp.Rational(m.group(2))
    assert got == o.bounds
    lin = o.linearize()
    m = re.fullmatch(r"(\w+) at (.+) \(max Re (\S+)\)", row[8])
    assert m, row[8]
    assert m.group(1) == lin.verdict
    probe = dict(kv.split(" = ") for kv in m.group(2).split(", "))
    assert {g: float(v) for g, v in probe.items()} == pytest.approx({g: float(v) for g, v in lin.gains.items()}, rel=1e-5)
    assert m.group(3) == _g3(lin.max_re)
    assert row[9] == f"**{o.verdict()}**"


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_check_json_exit_code_matches_the_oracle(path: Path) -> None:
    import json

    o = build(path)
    result = runner.invoke(app, ["check", str(path), "--json"])
    expected = {"pass": 0, "fail": 1, "inconclusive": 3}[o.verdict()]
    assert result.exit_code == expected
    doc = json.loads(result.stdout)
    assert doc["verdict"] == o.verdict()
    assert doc["exact"]["beta"] == [[str(e) for e in o.beta.row(i)] for i in range(o.n)]


VARIANTS = [
    ("cable_robot", {"x_d": "1/2", "y_d": "-2"}), ("cable_robot", {"b": "3", "x_d": "2"}),
    ("cable_robot", {"y_d": "1"}),  # beta33 = -m g / y_d < 0 off every invariant: no gain
    ("pendubot", {"X0": "30"}), ("pendubot", {"a1": "2", "X0": "60"}), ("pendubot", {"c5": "3"}),
    ("acrobot", {"c4": "5"}),  # rho < 0 (systems/acrobot.yaml): no gain
    ("acrobot", {"a3": "3"}), ("inertia_wheel", {"a2": "-3", "a3": "10"}),
    ("inertia_wheel", {"I2": "1/3"}), ("ball_beam", {"kap": "2"}), ("ball_beam", {"phi": "3", "lam": "2"}),
    ("cart_pole", {"b1": "-12", "X0": "200"}), ("vtol", {"m13": "3/2"}), ("vtol", {"eps": "1/4"}),
]


@pytest.mark.parametrize(("stem", "overrides"), VARIANTS, ids=lambda v: v if isinstance(v, str) else ",".join(f"{k}={x}" for k, x in v.items()))
def test_parameter_variants_match_the_oracle(stem: str, overrides: dict[str, str]) -> None:
    # Other numbers for the same designs (--set), so that agreement is not an accident of
    # the bundled values: beta, alpha, cases, bounds and the verdict.
    from idapbc_cli.analysis.check import CheckOptions

    path = SYSTEMS / f"{stem}.yaml"
    o = build(path, overrides)
    r = run_check(path, CheckOptions(set=overrides))
    assert r.matrices is not None
    assert r.matrices.beta == o.beta
    assert all(r.matrices.alpha[g] == o.alpha[g] for g in o.gains)
    if o.two_by_two is not None:
        assert r.cases == o.two_by_two.cases and r.two_by_two is not None and r.two_by_two.rho == o.two_by_two.rho
    for g, b in o.bounds.items():
        if b is None:
            assert r.bounds[g].lower is None
        else:
            assert r.bounds[g].lower == pytest.approx(float(b), rel=1e-12, abs=1e-300)
    assert r.verdict.value == o.verdict()


def _sweep_points(o: Oracle) -> dict[str, list[float]]:
    """Three grid values per gain, from half to five times the oracle's bound (0.5 to 3 when it is 0)."""
    out = {}
    for g in o.gains:
        b = o.bounds[g]
        assert b is not None
        lo = float(b)
        out[g] = [lo / 2, 2 * lo, 5 * lo] if lo > 0 else [0.5, 1.0, 3.0]
    return out


def _oracle_point_verdict(o: Oracle, gains: dict[str, float]) -> tuple[float, str | None, float | None, str]:
    """min eig of C(k), linearization verdict and max Re, and the point's verdict."""
    C = np.array(o.condition({g: sp.Float(v, 30) for g, v in gains.items()}).evalf(30).tolist(), dtype=float)
    lam = float(np.linalg.eigvalsh(C)[0])
    if lam <= 0:
        return lam, None, None, "fail"
    lin = o.linearize({g: sp.nsimplify(v, rational=True) for g, v in gains.items()})
    verdict = {"hurwitz": "pass", "unstable": "fail"}.get(lin.verdict, "pass" if o.eta_exact else "inconclusive")
    return lam, lin.verdict, lin.max_re, verdict


@pytest.mark.parametrize("path", [p for p in ALL if p.stem != "toy"], ids=lambda p: p.stem)
def test_sweep_matches_the_oracle_point_by_point(path: Path) -> None:
    # sweep's vectorized stage (lambdify, batched eigvalsh, its own linearization) is a
    # separate implementation from check's: compare it with the oracle at every point.
    import csv
    import io

    o = build(path)
    pts = _sweep_points(o)
    args = ["sweep", str(path), "--linearize"]
    for g, vals in pts.items():
        args += ["--grid", f"{g}={vals[0]!r}:{vals[-1]!r}:3"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(line for line in io.StringIO(result.stdout) if not line.startswith("#")))
    assert len(rows) == 3 ** len(pts)
    for row in rows:
        gains = {g: float(row[g]) for g in o.gains}
        lam, lin_v, mre, verdict = _oracle_point_verdict(o, gains)
        assert float(row["min_eig"]) == pytest.approx(lam, rel=1e-9, abs=1e-12), row
        assert row["gains_ok"] == ("true" if lam > 0 else "false")
        assert float(row[f"bound_{o.gains[0]}"]) == pytest.approx(float(o.bounds[o.gains[0]]), rel=1e-12, abs=1e-300)
        if lin_v is not None:
            assert row["linearization"] == lin_v, row
            if lin_v != "marginal":
                assert float(row["max_re"]) == pytest.approx(mre, rel=1e-7), row
        assert row["verdict"] == verdict, row


def test_cable_robot_beta_comes_from_differentiating_G_perp() -> None:
    # docs/method.md: inside Jg, G_perp(q) must be differentiated, because grad V = (0, m g, 0) does
    # not vanish at q_d. V = m g y is linear, so freezing G_perp at q_d gives Jg = 0 and
    # beta = 0; the product rule gives Jg = (dG_perp/dq)^T-contraction with grad V:
    # d/dq (-b z m g) = (0, 0, -b m g), so beta_33 = -m g / y_d = 9.81 (b cancels in D).
    o, r = both(SYSTEMS / "cable_robot.yaml")
    q = o.q
    V = sp.Rational(981, 100) * q[1]  # m g y with m = 1
    frozen = o.G_perp * sp.hessian(V, q)  # G_perp(q_d) = (0, 0, b y_d) = (0, 0, -2)
    assert frozen == sp.zeros(1, 3)
    assert o.Jg == sp.Matrix([[0, 0, -2 * sp.Rational(981, 100)]])
    assert o.beta == sp.diag(0, 0, sp.Rational(981, 100))
    assert r.matrices is not None and r.matrices.beta == o.beta


def test_the_oracle_never_imports_the_tool() -> None:
    import subprocess
    import sys

    import oracle

    src = Path(oracle.__file__).read_text()
    assert not re.search(r"^\s*(from|import)\s+idapbc", src, flags=re.MULTILINE)
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import oracle; oracle.build(sys.argv[2]);"
        " assert not [m for m in sys.modules if m.startswith('idapbc')], 'idapbc imported'"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(Path(oracle.__file__).parent), str(SYSTEMS / "pendubot.yaml")],
        capture_output=True, text=True, check=False,
    )
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("r_star", ["1/2", "1", "-3/4"])
def test_ball_beam_off_origin_matches_the_oracle(r_star: str, tmp_path: Path) -> None:
    # systems/ball_beam.yaml: any r* is assignable, and away from 0 the figures involve
    # exp(-kap^2 r*^2): not rational, so the tool's tolerant decisions are exercised.
    text = (SYSTEMS / "ball_beam.yaml").read_text()
    old = "equilibrium: {q1: 0, q2: 0}"
    assert old in text
    path = tmp_path / "ball_beam_off.yaml"
    path.write_text(text.replace(old, f'equilibrium: {{q1: "{r_star}", q2: 0}}'))
    o, r = build(path), run_check(path)
    cm = r.matrices
    assert cm is not None and r.two_by_two is not None and o.two_by_two is not None
    assert sp.simplify(cm.beta - o.beta) == sp.zeros(2, 2)
    assert sp.simplify(cm.alpha["k"] - o.alpha["k"]) == sp.zeros(2, 2)
    assert r.cases == o.two_by_two.cases
    b = o.bounds["k"]
    assert b is not None and r.bounds["k"].lower == pytest.approx(float(b), rel=1e-12)
    lin_o = o.linearize()
    assert r.linearization is not None and r.linearization.verdict.value == lin_o.verdict
    assert r.linearization.max_real_part == pytest.approx(lin_o.max_re, rel=1e-8)
    assert r.verdict.value == o.verdict()


@pytest.mark.parametrize(
    "overrides", [{}, {"a2": "-3", "a3": "10"}, {"I2": "1/3"}], ids=["file", "a2=-3,a3=10", "I2=1/3"]
)
def test_classical_route_matches_the_oracle(overrides: dict[str, str]) -> None:
    # iwp_vdn.yaml gives Ortega et al.'s particular solution Vdn of (5): V_d = Vdn + V_dh,
    # with Hess(Vdn)(q_d) in place of beta (check's 'classical' block).
    from idapbc_cli.analysis.check import CheckOptions

    path = DATA / "iwp_vdn.yaml"
    o = build(path, overrides)
    r = run_check(path, CheckOptions(set=overrides))
    assert o.classical is not None and r.classical is not None
    assert r.classical.hessian == o.classical.hessian
    assert r.classical.gradient_zero is o.classical.gradient_zero
    assert r.classical.feasible is o.classical.feasible
    for g, b in o.classical.bounds.items():
        assert b is not None
        assert r.classical.bounds[g].lower == pytest.approx(float(b), rel=1e-12, abs=1e-300)


_small = st.integers(min_value=-6, max_value=6)


@given(_small, _small, _small, _small, _small)
@example(0, 1, 4, 1, 0)  # alpha_1 = 0, beta_3 = 0 (marginal_not_exact.yaml): A2, A3
@example(1, 1, 0, 0, 0)  # beta = 0: A1, A2, A3 all hold, rho = 0, no gain
@example(1, 0, 1, 0, 0)  # rho = 0 with beta >= 0 (test_render's boundary case)
@example(1, 1, -1, -1, 0)  # beta_3 = 0 on A1/A3
@example(3, 1, -1, 0, -1)  # beta < 0: infeasible
@example(1, 2, 2, 0, 3)  # beta > 0: PD
def test_cases_rho_and_bound_of_random_2x2_match_the_oracle(u1: int, u2: int, b1: int, b2: int, b3: int) -> None:
    # Small integers hit the boundaries of (14) often (b1 = 0, b1 b3 = 0, det beta = 0,
    # alpha_1 = 0): every case that holds must be reported, as docs/method.md says.
    from idapbc_cli.analysis.classify import classify_2x2

    if u1 == 0 and u2 == 0:
        return
    a = sp.Matrix([[u1 * u1, u1 * u2], [u1 * u2, u2 * u2]])
    b = sp.Matrix([[b1, b2], [b2, b3]])
    mine = cases_2x2(a, b)
    t = classify_2x2(a, b)
    assert [c.value for c in t.cases] == mine.cases
    assert t.rho == mine.rho
    exact = largest_root_bound(a, b)
    if exact is None:
        assert t.bound15 is None
    else:
        assert t.bound15 is not None and sp.Max(t.bound15, 0) == sp.Max(exact, 0)
