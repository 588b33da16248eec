"""An n - m = 2 design whose correction exists, through check, simulate and controller --correct.

tests/data/coupled_4dof_corrected.yaml (n = 4, m = 2; derivation in its comments): M = I,
G = [e1, e2], G_perp = [e3; e4], Jg = [[s, 0, -1, 1], [0, s, 1, -1]],
M_d = [[2 I, B], [B, 2 I]], B = [[1, b], [b, 1]], s = 10, b = -1/3, Kv = 10 I, k1 = k2 = 5.

Derived here by hand (sympy, no oracle, no idapbc_cli): with M = I, J_C is symmetric iff
T = (D + G C) M_d is symmetric. The rows of T are [C M_d; Jg M_d], so T is symmetric iff
Jg M_d G_perp^T = X is symmetric (it is: X = [[8, -4/3], [-4/3, 8]]) and
C M_d = [T11, (Jg M_d [e1 e2])^T] with T11 symmetric and free. So
C(T11) = [T11, T21^T] M_d^-1, and the minimum-norm C minimises |C(T11)|_F over the three
entries of T11, a linear least-squares problem solved here by its normal equations. Result:
C = [[7/2, -1/2, 15/2, 3/2], [-1/2, 7/2, 3/2, 15/2]]; the oracle's pseudo-inverse route
(tests/oracle.py) agrees. The per-gain infima with beta_C = M_d^-1 (D + G C) are
k_i > 15849/4480 = 3.5377 (oracle, by two methods), up from 504657/358400 = 1.408 without C.
At k = 5 the corrected linearization is hurwitz (max Re = -0.20457), the uncorrected one
unstable (+0.23336).

Also: a correction that exists while (8) is infeasible (issue 18), in two designs:

* the same file with b = 4/5: X = [[8, 10], [10, 8]] is symmetric, so C exists, but its
  eigenvalues are 18 and -2. With a full set of invariants the common null space of the
  alpha_i is N = range(M^-1 M_d G_perp^T), and N^T J_C N = N^T J N = X whatever C is
  (G_perp G C = 0): Finsler's test fails for every C. On an orthonormal basis of N
  (N^T N = [[5 + b^2, 2 b], [2 b, 5 + b^2]], common eigenvectors (1, 1) and (1, -1)) the
  restricted eigenvalues are 18/7.24 = 2.48619 and -2/4.04 = -0.49505;
* the inertia wheel with a2 = 2 (n - m = 1, so C always exists): X = Jg M^-1 M_d G_perp^T =
  [-m3, 0] diag(1/I1, 1/I2) (a1 + a2, a2 + a3)^T = -m3 (a1 + a2)/I1 = -30 < 0. The restricted
  eigenvalue is X/|N|^2 with N = M^-1 M_d G_perp^T = (3, 70): -30/4909; and
  rho = w^T beta_C w with w = N/3: X/9 = -10/3.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from oracle import build, correction, plant_field
from scipy.integrate import solve_ivp
from test_corrected_export_converges import export
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
FILE = ROOT / "tests" / "data" / "coupled_4dof_corrected.yaml"
IWP = ROOT / "systems" / "inertia_wheel.yaml"
runner = CliRunner()
R = sp.Rational


def _hand(s: sp.Expr = R(10), b: sp.Expr = R(-1, 3)) -> dict[str, sp.Matrix]:
    B = sp.Matrix([[1, b], [b, 1]])
    I2, Z2 = sp.eye(2), sp.zeros(2)
    Md = sp.Matrix(sp.BlockMatrix([[2 * I2, B], [B, 2 * I2]]))
    Jg = sp.Matrix([[s, 0, -1, 1], [0, s, 1, -1]])
    Gp = sp.Matrix.hstack(Z2, I2)
    G = sp.Matrix.vstack(I2, Z2)
    X = Jg * Md * Gp.T
    T21 = Jg * Md * G  # the lower-left block of T
    t1, t2, t3 = sp.symbols("t1 t2 t3")
    C_of_t = sp.Matrix.hstack(sp.Matrix([[t1, t2], [t2, t3]]), T21.T) * Md.inv()
    cost = sum(e**2 for e in C_of_t)
    sol = sp.solve([sp.diff(cost, t) for t in (t1, t2, t3)], [t1, t2, t3], dict=True)
    assert len(sol) == 1
    C = C_of_t.subs(sol[0])
    D = sp.Matrix.vstack(sp.zeros(2, 4), Jg)
    J = Md.inv() * D
    J_C = Md.inv() * (D + G * C)
    return {"X": X, "C": C, "J": J, "J_C": J_C, "Md": Md, "G": G}


def _json(*args: str) -> tuple[int, dict]:
    res = runner.invoke(app, [*args, "--json"])
    return res.exit_code, json.loads(res.stdout)


def test_hand_derivation_and_oracle_agree() -> None:
    h = _hand()
    assert h["X"] == sp.Matrix([[8, R(-4, 3)], [R(-4, 3), 8]])
    assert h["C"] == sp.Matrix([[R(7, 2), R(-1, 2), R(15, 2), R(3, 2)], [R(-1, 2), R(7, 2), R(3, 2), R(15, 2)]])
    assert h["J_C"] == h["J_C"].T and h["J"] != h["J"].T
    o = build(FILE)
    c = correction(o)
    assert c.exists and c.X == h["X"] and c.C == h["C"] and c.J_C == h["J_C"] and o.J == h["J"]
    assert c.bounds == c.schur == {"k1": R(15849, 4480), "k2": R(15849, 4480)}
    assert o.bounds == {"k1": R(504657, 358400), "k2": R(504657, 358400)}
    assert o.linearize({"k1": 5, "k2": 5}, c.C).verdict == "hurwitz"
    assert o.linearize({"k1": 5, "k2": 5}).verdict == "unstable"


def test_check_correct_matches_the_derivation() -> None:
    h = _hand()
    o = build(FILE)
    c = correction(o)
    code, doc = _json("check", str(FILE), "--correct")
    assert code == 0 and doc["verdict"] == "pass"
    cj = doc["correction"]
    assert cj["exists"] is True
    assert sp.Matrix([[sp.Rational(e) for e in row] for row in cj["C_exact"]]) == h["C"]
    assert np.array(cj["beta"]) == pytest.approx(np.array(h["J_C"].tolist(), dtype=float), rel=1e-14, abs=1e-14)
    for g in ("k1", "k2"):
        assert sp.Rational(cj["bounds"][g]["exact"]) == R(15849, 4480)
    lin = o.linearize({"k1": 5, "k2": 5}, c.C)
    assert cj["linearization"]["verdict"] == "hurwitz"
    assert cj["linearization"]["max_real_part"] == pytest.approx(lin.max_re, rel=1e-9)
    assert lin.max_re == pytest.approx(-0.20457265283, rel=1e-9)
    assert cj["linearization"]["Kv"] == [[10.0, 0.0], [0.0, 10.0]]
    # The paper's law on the same file: eta not exact and unstable at k = 5 (max Re = +0.23336).
    code, plain = _json("check", str(FILE))
    assert code == 1 and plain["linearization"]["verdict"] == "unstable"
    assert plain["linearization"]["max_real_part"] == pytest.approx(o.linearize({"k1": 5, "k2": 5}).max_re, rel=1e-9)


def test_controller_correct_converges_on_the_independent_plant(tmp_path: Path) -> None:
    mod = export(FILE, tmp_path / "law_4dof.py")
    assert mod.CORRECTED is True and mod.GAINS == {"k1": 5.0, "k2": 5.0}
    assert np.asarray(mod.C) == pytest.approx(np.array(_hand()["C"].tolist(), dtype=float), rel=1e-15)
    pf = plant_field(FILE)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return pf.rhs(x, mod.u(x[:4], x[4:]))

    horizon = 7.0 / 0.20457  # 7 time constants of the corrected linearization
    for dq0 in ([0.3, 0.0, 0.0, 0.0], [0.0, 0.0, 0.3, 0.0], [0.05, -0.05, 0.05, -0.05]):
        x0 = np.concatenate([dq0, np.zeros(4)])
        sol = solve_ivp(rhs, (0.0, horizon), x0, method="DOP853", rtol=1e-7, atol=1e-9)
        assert sol.status == 0
        dev = np.abs(sol.y)
        assert dev[:4, -1].max() <= 1e-2 * dev[:4].max() and dev[4:, -1].max() <= 1e-2 * dev[4:].max(), dq0


def test_simulate_correct_matches_an_independent_integration(tmp_path: Path) -> None:
    q0 = [0.3, 0.05, -0.05, 0.05]
    t_end = 20.0
    code, doc = _json("simulate", str(FILE), "--correct", "--t", str(t_end), "--samples", "3",
                      *[a for i, v in enumerate(q0) for a in ("--q0", f"q{i + 1}={v}")])
    assert code == 0 and doc["completed"] is True
    assert sp.Matrix([[sp.Rational(e) for e in row] for row in doc["correction"]["C_exact"]]) == _hand()["C"]
    # H_d at the start, by hand: V_dh = k/2 (z1^2 + z2^2), z1 = 2 q1 - q3 - b q4, z2 = 2 q2 - b q3 - q4.
    q1, q2, q3, q4 = (R(str(v)) for v in q0)
    b = R(-1, 3)
    hd0 = R(5, 2) * ((2 * q1 - q3 - b * q4) ** 2 + (2 * q2 - b * q3 - q4) ** 2)
    assert doc["Hd_start"] == pytest.approx(float(hd0), rel=1e-12)
    # Second method: the exported law on the oracle's plant, DOP853 instead of simulate's LSODA.
    mod = export(FILE, tmp_path / "law_4dof_sim.py")
    pf = plant_field(FILE)
    sol = solve_ivp(lambda t, x: pf.rhs(x, mod.u(x[:4], x[4:])), (0.0, t_end), np.concatenate([q0, np.zeros(4)]),
                    method="DOP853", rtol=1e-10, atol=1e-12)
    assert sol.status == 0
    assert np.array(doc["final_state"]) == pytest.approx(sol.y[:, -1], abs=1e-6 * np.abs(sol.y).max())
    assert doc["final_distance"] < 0.1 * max(abs(v) for v in q0)  # 4 time constants: e^-4 = 0.018


# ----------------------------------------------------------------------------- (8) infeasible, C exists


def test_4dof_with_b_four_fifths_has_c_but_no_gain() -> None:
    b = R(4, 5)
    h = _hand(b=b)
    assert h["X"] == h["X"].T and sorted(h["X"].eigenvals()) == [-2, 18]
    code, doc = _json("check", str(FILE), "--correct", "--set", "b=4/5")
    assert code == 1 and doc["verdict"] == "fail" and doc["exit_code"] == 1
    cj = doc["correction"]
    assert cj["exists"] is True and cj["verdict"] == "fail"
    assert sp.Matrix([[sp.Rational(e) for e in row] for row in cj["C_exact"]]) == h["C"]
    assert all(v["lower"] is None and v["exact"] is None for v in cj["bounds"].values())
    res = runner.invoke(app, ["check", str(FILE), "--correct", "--set", "b=4/5"])
    section = res.stdout.split("Exactness correction", 1)[1]
    assert "beta is not positive definite on the 2-dimensional common null space" in section
    # X's eigenvalues 18 on (1, 1) and -2 on (1, -1), over those of N^T N, 5 + b^2 +- 2 b.
    eig = sorted([18 / float(5 + b**2 + 2 * b), -2 / float(5 + b**2 - 2 * b)])
    assert eig == pytest.approx([-0.49505, 2.48619], abs=1e-5)
    assert f"{eig[0]:.5f}, {eig[1]:.5f}" in section
    # Without the correction the same Finsler test fails ("change M_d"): C does not move it.
    code, plain = _json("check", str(FILE), "--set", "b=4/5")
    assert code == 1 and plain["feasible"] is False and "change M_d" in plain["reason"]


def test_inertia_wheel_with_a2_two_has_c_but_no_gain() -> None:
    code, doc = _json("check", str(IWP), "--correct", "--set", "a2=2")
    assert code == 1 and doc["verdict"] == "fail"
    cj = doc["correction"]
    assert cj["exists"] is True and cj["verdict"] == "fail" and cj["linearization"] is None
    assert cj["bounds"]["k"]["lower"] is None
    o = build(IWP, {"a2": 2})
    c = correction(o)
    assert c.exists and c.X == sp.Matrix([[-30]]) and c.finsler is False and c.bounds == {"k": None}
    assert sp.Matrix([[sp.Rational(e) for e in row] for row in cj["C_exact"]]) == c.C
    assert c.two_by_two is not None and c.two_by_two.rho == R(-10, 3) and c.two_by_two.cases == ["infeasible"]
    res = runner.invoke(app, ["check", str(IWP), "--correct", "--set", "a2=2"])
    section = res.stdout.split("Exactness correction", 1)[1]
    assert f"{-30 / 4909:.6g}" in section and "rho = -10/3" in section


# Two files whose given gains meet an infeasible corrected (8): this file with b = 4/5 (two
# gains) and tests/data/toy.yaml (one gain; its Finsler eigenvalue -2.943 is C-independent).
INFEASIBLE_GIVEN = [
    pytest.param([str(FILE), "--set", "b=4/5"], id="4dof-b=4/5"),
    pytest.param([str(ROOT / "tests" / "data" / "toy.yaml")], id="toy"),
]


@pytest.mark.parametrize("args", INFEASIBLE_GIVEN)
def test_infeasible_corrected_design_fails_whatever_the_wording(args: list[str]) -> None:
    code, doc = _json("check", *args, "--correct")
    _, plain = _json("check", *args)
    assert code == 1 and doc["verdict"] == "fail" and plain["verdict"] == "fail"
    assert plain["feasible"] is False and plain["linearization"] is None
    cj = doc["correction"]
    assert cj["exists"] is True and cj["verdict"] == "fail"
    assert all(v["lower"] is None for v in cj["bounds"].values())


# Failed before the one rule of issue 18 (the corrected verdict had its own wording).
@pytest.mark.parametrize("args", INFEASIBLE_GIVEN)
def test_infeasible_corrected_reason_does_not_depend_on_given_gains(args: list[str]) -> None:
    _, doc = _json("check", *args, "--correct")
    reason = doc["correction"]["reason"]
    assert "holds for no gains" in reason and "works" not in reason


# Failed before the one rule of issue 18: the corrected law was linearized although no gain satisfies (8).
@pytest.mark.parametrize("args", INFEASIBLE_GIVEN)
def test_infeasible_corrected_design_is_not_linearized_like_the_papers(args: list[str]) -> None:
    _, plain = _json("check", *args)
    _, doc = _json("check", *args, "--correct")
    assert plain["linearization"] is None
    assert doc["correction"]["linearization"] is None
