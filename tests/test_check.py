"""`idapbc check` on the bundled systems: the paper's figures, LMI, linearization, verdicts.

Expected figures come from the paper (section IV), from hand derivations in the
comments, or from a second method (sympy characteristic polynomials, finite
differences of the independently written nonlinear vector field in simulate.py).
"""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
import yaml
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckOptions, check_system, load_system, run_check
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
DATA = Path(__file__).resolve().parent / "data"
runner = CliRunner()


def params(name: str) -> dict[str, Fraction]:
    """Numeric parameters read straight from the YAML (independent of the tool's parser)."""
    raw = yaml.safe_load((SYSTEMS / name).read_text())["parameters"]
    return {k: Fraction(str(v)) for k, v in raw.items() if isinstance(v, (int, float)) or (isinstance(v, str) and v.replace("/", "").replace("-", "").isdigit())}


def test_pendubot_reproduces_paper_numbers() -> None:
    r = run_check(SYSTEMS / "pendubot.yaml")
    cm = r.matrices
    assert cm is not None
    R = sp.Rational
    assert cm.alpha["k"] == sp.Matrix([[1, R(5, 9)], [R(5, 9), R(25, 81)]])
    assert cm.beta == sp.Matrix([[-550, -420], [-420, -290]])
    assert r.case == "A1" and r.cases == ["A1"]
    assert f"{r.rho:.2f}" == "6.91"
    assert r.bounds["k"].exact == "68445/28"  # 16900/rho = 16900 * 81/560
    assert f"{r.bounds['k'].lower:.2f}" == "2444.46"
    assert r.method.value == "formula-15"


def test_pendubot_verdict_is_fail_with_reason() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml")])
    assert result.exit_code == 1
    out = " ".join(result.output.split())
    assert "condition (8) holds for k > 2444.46, but the closed loop is unstable at the probe k = 4888.93" in out
    assert "eta is not exact here, so Theorem 1 does not apply" in out


def test_pendubot_linearization_unstable_by_routh_hurwitz() -> None:
    # Independent: the Pendubot's A_cl written by hand (M, M_d^-1, Jg at q_d) and its
    # characteristic polynomial from sympy; the third Hurwitz determinant is negative.
    k, c = sp.Rational(4888928571428572, 10**12), 1
    M = sp.Matrix([[8, sp.Rational(5, 2)], [sp.Rational(5, 2), 1]])
    Mdi = sp.Matrix([[1, -5], [-5, 27]])
    H = k * sp.Matrix([[1, sp.Rational(5, 9)], [sp.Rational(5, 9), sp.Rational(25, 81)]])
    D = sp.Matrix([[0, 0], [-20, -20]])  # e2 (d/dq)(dV/dq2) = -c5 g (1, 1)
    G = sp.Matrix([[1], [0]])
    A = sp.Matrix(sp.BlockMatrix([[sp.zeros(2), M.inv()], [-(Mdi.inv() * M.inv() * H + D), -G * c * G.T * Mdi]]))
    a = sp.Poly(A.charpoly(sp.Symbol("s")).as_expr(), sp.Symbol("s")).all_coeffs()
    a0, a1, a2, a3, a4 = a
    h3 = a1 * a2 * a3 - a0 * a3**2 - a1**2 * a4
    assert h3 < 0
    r = run_check(SYSTEMS / "pendubot.yaml")
    assert r.linearization is not None and r.linearization.verdict.value == "unstable"
    assert r.linearization.max_real_part > 0


def test_cable_robot_matrices_of_section_IVA() -> None:
    p = params("cable_robot.yaml")
    r = run_check(SYSTEMS / "cable_robot.yaml")
    cm = r.matrices
    assert cm is not None
    yd, zd = p["y_d"], Fraction(0)
    assert cm.alpha["k1"] == sp.diag(1, 0, 0)
    assert cm.alpha["k2"] == sp.diag(0, sp.Rational(4 * yd * yd), 0)
    beta33 = -p["m"] * p["g"] * yd / (yd**2 + zd**2)
    assert cm.beta == sp.diag(0, 0, sp.Rational(beta33.numerator, beta33.denominator))
    assert r.eta_skew_norm == 0


def test_cable_robot_lmi_feasible_for_all_positive_gains_and_marginal_pass() -> None:
    r = run_check(SYSTEMS / "cable_robot.yaml")
    assert r.method.value == "lmi"
    assert r.lmi is not None and r.lmi.outcome.value == "feasible" and r.lmi.solver == "CLARABEL"
    assert r.lmi.min_eig_verified is not None and r.lmi.min_eig_verified > 0
    assert r.bounds["k1"].lower == 0 and r.bounds["k2"].lower == 0
    # Given gains k1 = k2 = 10 (file): C = diag(10, 40, 9.81) -> min eig 9.81.
    assert r.given_min_eig == pytest.approx(9.81)
    assert r.linearization is not None and r.linearization.verdict.value == "marginal"
    assert r.verdict.value == "pass"
    assert "eta is exact, so Theorem 1's Lyapunov function H_d + eta exists" in r.reason


def test_cable_robot_json_schema() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "cable_robot.yaml"), "--json"])
    assert result.exit_code == 0
    doc = json.loads(result.stdout)
    for key in ("schema", "system", "checks", "gains", "alpha", "beta", "eta_skew_norm", "case", "cases",
                "rho", "feasible", "bounds", "method", "warnings", "verdict", "lmi", "linearization"):
        assert key in doc
    assert doc["schema"] == "idapbc.check/1"
    assert doc["method"] == "lmi"
    assert set(doc["lmi"]) >= {"objective", "status", "solver", "gains", "margin", "min_eig_verified", "per_gain_infimum"}
    assert doc["linearization"]["verdict"] == "marginal"
    assert doc["bounds"]["k1"] == {"lower": 0.0, "upper": None, "strict": True, "exact": "0"}


def test_infeasible_multi_gain_lmi_and_finsler_agree() -> None:
    # y_d = +1: beta33 = -m g / y_d = -9.81 on the direction (z) no invariant shapes.
    result = runner.invoke(app, ["check", str(SYSTEMS / "cable_robot.yaml"), "--set", "y_d=1", "--json"])
    assert result.exit_code == 1
    doc = json.loads(result.stdout)
    assert doc["feasible"] is False
    assert doc["finsler"]["feasible"] is False
    assert doc["finsler"]["restricted_eigenvalues"] == pytest.approx([-9.81])
    assert doc["lmi"]["outcome"] == "infeasible"
    assert "change M_d" in doc["reason"] and "the LMI agrees" in doc["reason"]


def test_one_gain_lmi_agrees_with_exact_bound() -> None:
    r = check_system(load_system(SYSTEMS / "pendubot.yaml"), CheckOptions(force_lmi=True))
    assert r.method.value == "lmi"
    exact = 16900 * 81 / 560
    lo = r.bounds["k"].lower
    assert lo is not None
    # The LMI solves C(k) >= eps I with eps = 1e-6 |beta|, which moves the bound up a little.
    assert lo == pytest.approx(exact, rel=2e-4) and lo > exact


def test_solver_failure_is_inconclusive(monkeypatch: pytest.MonkeyPatch) -> None:
    import cvxpy

    from idapbc_cli.analysis import lmi

    def broken(problem: object, solver: str) -> str:
        raise cvxpy.error.SolverError(f"{solver} exploded (mocked)")

    monkeypatch.setattr(lmi, "_call_solver", broken)
    # Without given gains nothing but the solver could settle the LMI.
    result = runner.invoke(app, ["check", str(DATA / "cable_robot_nogains.yaml"), "--json"])
    assert result.exit_code == 3
    doc = json.loads(result.stdout)
    assert doc["verdict"] == "inconclusive"
    assert doc["lmi"]["outcome"] == "inconclusive"


def test_vtol_two_gains() -> None:
    r = run_check(SYSTEMS / "vtol.yaml")
    cm = r.matrices
    assert cm is not None and r.n == 3 and cm.gains == ("k1", "k2")
    assert r.lmi is not None and r.lmi.outcome.value == "feasible"
    # Hand: with M = I, Md constant, Gperp = (cos q3, sin q3, -eps), V = g/eps cos q3:
    # Gperp grad V = g sin q3 -> Jg = (0, 0, g cos 0) = (0, 0, g); Gperp(0) = (1, 0, -eps).
    g, eps = sp.Rational(981, 100), sp.Rational(1, 2)
    Gp = sp.Matrix([[1, 0, -eps]])
    Jg = sp.Matrix([[0, 0, g]])
    Md = sp.Matrix([[2, 0, sp.Rational(5, 4)], [0, 1, 0], [sp.Rational(5, 4), 0, sp.Rational(3, 2)]])
    J = Md.inv() * Gp.T * (Gp * Gp.T).inv() * Jg
    assert cm.beta == (J + J.T) / 2
    assert r.bounds["k2"].lower == 0
    assert r.bounds["k1"].exact == "567018/330625"


def test_acrobot_beta_matches_paper_formulas_symbolically() -> None:
    free = ["c1", "c2", "c3", "c4", "c5", "g", "a1", "a3"]
    sysm = load_system(SYSTEMS / "acrobot.yaml", {n: "null" for n in free})
    r = check_system(sysm, CheckOptions())
    assert r.symbolic and r.verdict.value == "inconclusive" and r.exit_code == 3
    c1, c2, c3, c4, c5, g, a1, a3 = (sp.Symbol(n, real=True) for n in free)
    mu = -1 / (1 + sp.sqrt(c1 / c2))
    a2 = mu * a1 / (1 + 2 * mu)
    den = a1 * a3 - a2**2
    b1 = (-c4 * g - c5 * g) / den * (a3 * c1 + a3 * c2 + 2 * a3 * c3 - a2 * c2 - a2 * c3)
    b2 = (-c5 * g) / (2 * den) * (a3 * c1 + a3 * c2 + 2 * a3 * c3 - a2 * c2 - a2 * c3) + (
        -c4 * g - c5 * g
    ) / (2 * den) * (a3 * c2 + a3 * c3 - a2 * c2)
    b3 = (-c5 * g) / den * (a3 * c2 + a3 * c3 - a2 * c2)
    beta = r.matrices.beta  # type: ignore[union-attr]
    for tool, paper in ((beta[0, 0], b1), (beta[0, 1], b2), (beta[1, 1], b3)):
        assert sp.simplify(tool - paper) == 0
    # alpha = (1, -mu)(1, -mu)^T as printed.
    alpha = r.matrices.alpha["k"]  # type: ignore[union-attr]
    assert sp.simplify(alpha[0, 1] + mu) == 0 and sp.simplify(alpha[1, 1] - mu**2) == 0


def test_symbolic_mode_cli_latex() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "acrobot.yaml"), "--set", "c5=null", "--latex"])
    assert result.exit_code == 3
    assert "\\beta = " in result.output and "c_{5}" in result.output


def test_acrobot_numbers() -> None:
    # c1 = 4, c2 = 1 -> mu = -1/3, a2 = mu a1/(1 + 2 mu) = -1; rho = 109/200 > 0 (A1), as the
    # corrected example gives: beta from the paper's (corrected) formulas with these numbers.
    r = run_check(SYSTEMS / "acrobot.yaml")
    assert r.case == "A1"
    assert r.two_by_two is not None and r.two_by_two.rho == sp.Rational(109, 200)


def test_naturally_stable_design_is_hurwitz_and_passes() -> None:
    # Fixture: M = M_d = [[2, 1], [1, 1]], V = 3(1 - cos q1), G = e2, z = q2, k = 1, Kv = 1.
    # By hand A_cl = [[0, M^-1], [-(H + D), -e2 e2^T M^-1]], H = diag(0, 1), D = diag(3, 0).
    r = run_check(DATA / "coupled_stable.yaml")
    assert r.eta_skew_norm == 0
    M = sp.Matrix([[2, 1], [1, 1]])
    Minv = M.inv()
    A = sp.Matrix(sp.BlockMatrix([[sp.zeros(2), Minv], [-sp.diag(3, 1), -sp.Matrix([[0, 0], [0, 1]]) * Minv]]))
    roots = sorted((complex(z) for z in sp.Poly(A.charpoly(sp.Symbol("s")).as_expr()).nroots()), key=lambda z: (-z.real, -z.imag))
    lin = r.linearization
    assert lin is not None and lin.verdict.value == "hurwitz"
    assert lin.max_real_part == pytest.approx(max(z.real for z in roots), rel=1e-9)
    assert np.allclose(sorted(lin.eigenvalues, key=lambda z: (-z.real, -z.imag)), roots, rtol=1e-9)
    assert r.verdict.value == "pass" and r.exit_code == 0


def test_theorem_only_judges_by_condition_8() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), "--theorem-only", "--json"])
    assert result.exit_code == 0
    doc = json.loads(result.stdout)
    assert doc["linearization"] is None and "as the paper does" in doc["reason"]


def test_given_gain_violating_condition_fails() -> None:
    # k = 2000 < 2444.46: det(k alpha + beta) = k rho + det beta = 2000*560/81 - 16900 < 0.
    result = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), "--gain", "k=2000", "--json"])
    assert result.exit_code == 1
    doc = json.loads(result.stdout)
    assert doc["given_ok"] is False
    C = 2000 * np.array([[1, 5 / 9], [5 / 9, 25 / 81]]) + np.array([[-550, -420], [-420, -290]])
    assert doc["given_min_eig"] == pytest.approx(np.linalg.eigvalsh(C)[0], rel=1e-9)


def test_unknown_gain_is_usage_error() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), "--gain", "kk=3"])
    assert result.exit_code == 2
    assert "--gain kk: unknown gain 'kk' (gains of pendubot: k)" in result.output


def test_scan_finds_no_hurwitz_gain_for_pendubot() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), "--scan", "--scan-range", "1:1e7", "--json"])
    doc = json.loads(result.stdout)
    assert doc["scan"]["intervals"] == []
    assert doc["scan"]["description"] == "none found in [1, 1e+07]" or doc["scan"]["description"].startswith("none found in [1, ")


def test_several_files_summary_and_worst_exit_code(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    result = runner.invoke(app, ["check", str(SYSTEMS / "cable_robot.yaml"), str(SYSTEMS / "pendubot.yaml"), str(bad)])
    assert result.exit_code == 2  # invalid beats fail beats pass
    assert "summary" in result.output
    result = runner.invoke(app, ["check", str(SYSTEMS / "cable_robot.yaml"), str(SYSTEMS / "pendubot.yaml"), "--json"])
    assert result.exit_code == 1
    docs = json.loads(result.stdout)
    assert [d["verdict"] for d in docs] == ["pass", "fail"]


def test_classical_route_with_vdn() -> None:
    # Ortega et al.'s particular solution Vdn = I1 m3/(a1 + a2) cos q1 = -10 cos q1:
    # Hess(Vdn)(0) = diag(10, 0); with alpha = (30, 1)(30, 1)^T every k > 0 works.
    r = run_check(DATA / "iwp_vdn.yaml")
    assert r.classical is not None
    assert r.classical.hessian == sp.diag(10, 0)
    assert r.classical.feasible is True and r.classical.bounds["k"].lower == 0
    assert any(c.id == "pde_full" and c.ok for c in r.checks)


def test_nonpositive_given_gain_is_refused() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), "--gain", "k=-3"])
    assert result.exit_code == 2
    assert "--gain k: gain k = -3: the gains k_i of V_dh (7) must be positive" in result.stderr  # names the option


def test_given_gains_decide_when_the_solver_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    # The LMI gives no answer, but the file's gains k1 = k2 = 10 satisfy (8) (min eig 9.81),
    # so feasibility is settled and the linearization decides, as without the failure.
    import cvxpy

    from idapbc_cli.analysis import lmi

    def broken(problem: object, solver: str) -> str:
        raise cvxpy.error.SolverError("mocked")

    monkeypatch.setattr(lmi, "_call_solver", broken)
    r = run_check(SYSTEMS / "cable_robot.yaml")
    assert r.lmi is not None and r.lmi.outcome.value == "inconclusive"
    assert r.given_ok is True and r.verdict.value == "pass"


def test_no_linearization_is_never_a_pass_when_eta_is_not_exact() -> None:
    r = check_system(load_system(SYSTEMS / "pendubot.yaml"), CheckOptions(linearize=False))
    assert r.verdict.value == "inconclusive"
