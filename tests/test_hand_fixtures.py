"""Hand-derived fixtures (tests/data/*.yaml, derivations in their header comments).

* nonorthogonal_gperp: n - m = 2 with non-orthogonal G_perp rows, where the projector
  P_perp and the paper's row sum give different beta and bounds (2/5 against 20/39);
* shared_gain: two invariants with one gain, a rank-2 alpha (bound 313/144);
* kv_matrix: the same design with a full, non-identity Kv, through check and sweep;
* the VTOL's max-margin LMI against its optimum derived by hand.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from oracle import build
from typer.testing import CliRunner

from idapbc_cli.cli import app

DATA = Path(__file__).resolve().parent / "data"
ROOT_SYSTEMS = Path(__file__).resolve().parents[1] / "systems"
R = sp.Rational
runner = CliRunner()


def check_json(path: Path, *args: str) -> tuple[int, dict]:
    result = runner.invoke(app, ["check", str(path), "--json", *args])
    return result.exit_code, json.loads(result.stdout)


def exact_matrix(rows: list[list[str]]) -> sp.Matrix:
    return sp.Matrix([[sp.Rational(e) for e in row] for row in rows])


# ----------------------------------------------------------------------------- projector

K_HESS = sp.Matrix([[0, 2, 0], [2, 3, 1], [0, 1, 2]])  # Hessian of V (constant)
ALPHA_E1 = sp.diag(1, 0, 0)


def gperp(t: sp.Expr) -> sp.Matrix:
    return sp.Matrix([[0, 1, 0], [0, t, 1]])


def projector(Gp: sp.Matrix) -> sp.Matrix:
    return Gp.T * (Gp * Gp.T).inv() * Gp


def row_sum(Gp: sp.Matrix) -> sp.Matrix:
    """The paper's sum_i G_i^T G_i / |G_i|^2 over the rows of G_perp."""
    out = sp.zeros(Gp.shape[1], Gp.shape[1])
    for i in range(Gp.shape[0]):
        r = Gp.row(i)
        out += r.T * r / (r * r.T)[0]
    return out


def one_gain_bound(alpha: sp.Matrix, beta: sp.Matrix) -> sp.Expr:
    k = sp.Symbol("k")
    return max(sp.real_roots(sp.Poly((k * alpha + beta).det(), k)))


def test_projector_and_row_sum_differ_and_the_tool_uses_the_projector() -> None:
    Gp = gperp(1)
    P, Q = projector(Gp), row_sum(Gp)
    assert P == sp.diag(0, 1, 1)
    assert Q == sp.Matrix([[0, 0, 0], [0, R(3, 2), R(1, 2)], [0, R(1, 2), R(1, 2)]])
    # M = M_d = I: J = D = (projector) K.
    J_proj, J_paper = P * K_HESS, Q * K_HESS
    beta_proj, beta_paper = (J_proj + J_proj.T) / 2, (J_paper + J_paper.T) / 2
    assert beta_proj == sp.Matrix([[0, 1, 0], [1, 3, 1], [0, 1, 2]])
    assert beta_paper == sp.Matrix([[0, R(3, 2), R(1, 2)], [R(3, 2), 5, R(9, 4)], [R(1, 2), R(9, 4), R(3, 2)]])
    assert one_gain_bound(ALPHA_E1, beta_proj) == R(2, 5)
    assert one_gain_bound(ALPHA_E1, beta_paper) == R(20, 39)

    code, doc = check_json(DATA / "nonorthogonal_gperp.yaml")
    assert exact_matrix(doc["exact"]["beta"]) == beta_proj != beta_paper
    assert exact_matrix(doc["exact"]["alpha"]["k"]) == ALPHA_E1
    assert doc["bounds"]["k"]["exact"] == "2/5"
    # The skew part: S = (J - J^T)/2 with J_21 = 2, J_12 = 0: |S| = sqrt(2).
    assert doc["eta_skew_norm"] == pytest.approx(2**0.5, rel=1e-12)
    # q1 is driven by nothing but itself (q1'' = -k q1 - q1'); q2, q3 are undamped: marginal,
    # and eta is not exact, so inconclusive.
    assert doc["linearization"]["verdict"] == "marginal"
    assert code == 3 and doc["verdict"] == "inconclusive"


@pytest.mark.parametrize("t", ["0", "-3", "7/2"])
def test_beta_does_not_depend_on_the_choice_of_G_perp_rows(t: str) -> None:
    # P_perp is the same for every t; the paper's row sum is not (except at t = 0).
    tt = sp.Rational(t)
    assert projector(gperp(tt)) == sp.diag(0, 1, 1)
    assert (row_sum(gperp(tt)) == sp.diag(0, 1, 1)) is (tt == 0)
    code, doc = check_json(DATA / "nonorthogonal_gperp.yaml", "--set", f"t={t}")
    assert exact_matrix(doc["exact"]["beta"]) == sp.Matrix([[0, 1, 0], [1, 3, 1], [0, 1, 2]])
    assert doc["bounds"]["k"]["exact"] == "2/5"
    assert code == 3


# ----------------------------------------------------------------------------- shared gain

ALPHA_SHARED = sp.Matrix([[5, -1, -2], [-1, 1, 0], [-2, 0, 1]])
BETA_SHARED = sp.Matrix([[R(-1, 2), R(-3, 4), R(-1, 4)], [R(-3, 4), -1, R(1, 4)], [R(-1, 4), R(1, 4), 3]])


def test_invariants_sharing_a_gain_give_one_rank_two_alpha() -> None:
    a, b = sp.Matrix([1, -1, 0]), sp.Matrix([2, 0, -1])
    assert a * a.T + b * b.T == ALPHA_SHARED and ALPHA_SHARED.rank() == 2
    k = sp.Symbol("k")
    assert sp.expand((k * ALPHA_SHARED + BETA_SHARED).det()) == 9 * k**2 - R(313, 16) * k
    code, doc = check_json(DATA / "shared_gain.yaml")
    assert doc["gains"] == ["k"]
    assert list(doc["alpha"]) == ["k"]
    assert exact_matrix(doc["exact"]["alpha"]["k"]) == ALPHA_SHARED
    assert exact_matrix(doc["exact"]["beta"]) == BETA_SHARED
    assert doc["finsler"]["null_dim"] == 1
    # v = (1, 1, 2)/sqrt(6): v^T beta v = 9/6.
    assert doc["finsler"]["restricted_eigenvalues"] == pytest.approx([1.5], rel=1e-12)
    assert doc["method"] == "exact" and doc["case"] is None
    assert doc["bounds"]["k"]["lower"] == pytest.approx(313 / 144, rel=1e-12)
    # The oracle's linearization at the probe 2 * 313/144 decides the verdict.
    assert code == {"pass": 0, "fail": 1, "inconclusive": 3}[build(DATA / "shared_gain.yaml").verdict()]


# ----------------------------------------------------------------------------- Kv


def a_cl(kv: float | np.ndarray, k: float) -> np.ndarray:
    """A_cl of the kv_matrix design, by hand: M = I, so A = [[0, I], [-(M_d H + D), -G Kv G^T M_d^-1]].

    ``kv`` is the file's parameter (Kv = [[kv, 1/2], [1/2, 1]]) or a whole 2 x 2 Kv.
    """
    Md = np.array([[2.0, 0.0, 1.0], [0.0, 2.0, 1.0], [1.0, 1.0, 2.0]])
    D = np.zeros((3, 3))
    D[2] = [1.0, 2.0, 3.0]
    G = np.eye(3)[:, :2]
    Kv = np.asarray(kv, float) if np.ndim(kv) == 2 else np.array([[kv, 0.5], [0.5, 1.0]])
    H = k * np.array(ALPHA_SHARED.tolist(), dtype=float)
    return np.block([[np.zeros((3, 3)), np.eye(3)], [-(Md @ H + D), -G @ Kv @ G.T @ np.linalg.inv(Md)]])


def max_re(A: np.ndarray) -> float:
    return float(np.max(np.linalg.eigvals(A).real))


def test_non_identity_kv_reaches_check_linearization() -> None:
    code, doc = check_json(DATA / "kv_matrix.yaml")
    lin = doc["linearization"]
    assert lin["Kv"] == [[2.0, 0.5], [0.5, 1.0]]
    k = lin["gains"]["k"]
    assert k == pytest.approx(2 * 313 / 144, rel=1e-12)
    A = a_cl(2.0, k)
    assert lin["max_real_part"] == pytest.approx(max_re(A), rel=1e-9)
    order = lambda z: (round(z.real, 6), round(z.imag, 6))  # noqa: E731
    got = sorted((complex(re, im) for re, im in lin["eigenvalues"]), key=order)
    want = sorted((complex(z) for z in np.linalg.eigvals(A)), key=order)
    assert np.allclose(got, want, rtol=1e-9)
    # Identity Kv would give a different spectrum: the file's Kv was used.
    assert abs(max_re(a_cl(np.eye(2), k)) - lin["max_real_part"]) > 1e-3
    assert code == (1 if max_re(A) > 0 else 0)


def test_non_identity_kv_reaches_sweep_linearization() -> None:
    result = runner.invoke(
        app,
        ["sweep", str(DATA / "kv_matrix.yaml"), "--grid", "k=3:12:4", "--grid", "kv=0.5:8:3:log", "--linearize"],
    )
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(line for line in io.StringIO(result.stdout) if not line.startswith("#")))
    assert len(rows) == 12
    for row in rows:
        k, kv = float(row["k"]), float(row["kv"])
        assert row["gains_ok"] == "true"  # every k > 313/144 satisfies (8)
        A = a_cl(kv, k)
        assert float(row["max_re"]) == pytest.approx(max_re(A), rel=1e-7, abs=1e-10 * np.linalg.norm(A))
        assert row["linearization"] == ("unstable" if max_re(A) > 0 else "hurwitz")


# ----------------------------------------------------------------------------- max-margin LMI


def test_max_margin_lmi_on_vtol_matches_the_hand_optimum() -> None:
    # VTOL: alpha_k2 = e2 e2^T and beta has no e2 entries, so C(k) splits into k2 (on e2)
    # and the (q1, q3) block k1 a a^T + beta_13 with a = (1, -11/4) (grad z1 at q_d).
    # lambda_min of that block grows with k1 (a a^T >= 0), so over 0 <= k_i <= 100 the
    # largest margin is t* = lambda_min(100 a a^T + beta_13), reached for any k2 >= t*.
    o = build(ROOT_SYSTEMS / "vtol.yaml")
    a = np.array([1.0, -11 / 4])
    assert o.alpha["k1"] == sp.Matrix([[1, 0, R(-11, 4)], [0, 0, 0], [R(-11, 4), 0, R(121, 16)]])
    b13 = np.array(o.beta.extract([0, 2], [0, 2]).evalf(30).tolist(), dtype=float)
    assert all(o.beta[1, j] == 0 for j in range(3))
    t_star = float(np.linalg.eigvalsh(100 * np.outer(a, a) + b13)[0])
    code, doc = check_json(ROOT_SYSTEMS / "vtol.yaml", "--objective", "max-margin", "--k-max", "100")
    lmi = doc["lmi"]
    assert lmi["objective"] == "max_margin" and lmi["outcome"] == "feasible"
    assert lmi["min_eig_verified"] == pytest.approx(t_star, rel=1e-6)
    k1, k2 = lmi["gains"]
    assert k1 == pytest.approx(100, rel=1e-4) and t_star * (1 - 1e-6) <= k2 <= 100 * (1 + 1e-6)
    assert code == 1  # the file's gains decide, and its linearization is unstable (oracle)
    assert build(ROOT_SYSTEMS / "vtol.yaml").verdict() == "fail"


@pytest.mark.parametrize("k_max", [1e-6, 1e-5, 1e-3, 1.0, 100.0])
def test_max_margin_lmi_decision_on_the_cable_robot(k_max: float) -> None:
    # C(k) = diag(k1, 4 k2, 9.81) (m = 1, y_d = -1): over 0 <= k_i <= k_max the largest
    # margin is t* = min(k_max, 9.81). The LMI is feasible iff t* reaches its margin
    # eps = 1e-6 |beta| = 9.81e-6.
    t_star = min(k_max, 9.81)
    code, doc = check_json(ROOT_SYSTEMS / "cable_robot.yaml", "--objective", "max-margin", "--k-max", repr(k_max))
    lmi = doc["lmi"]
    assert lmi["margin"] == pytest.approx(9.81e-6, rel=1e-12)
    assert lmi["outcome"] == ("feasible" if t_star >= 9.81e-6 else "infeasible")
    if lmi["outcome"] == "feasible":
        assert lmi["min_eig_verified"] == pytest.approx(t_star, rel=1e-4)


def test_max_margin_gains_stay_in_the_box_for_a_small_box() -> None:
    code, doc = check_json(ROOT_SYSTEMS / "cable_robot.yaml", "--objective", "max-margin", "--k-max", "1e-7")
    gains = doc["lmi"]["gains"]
    assert gains is not None
    assert all(0 <= k <= 1e-7 * (1 + 1e-3) for k in gains), gains
    # C(k) = diag(k1, 4 k2, 9.81): over the box the largest margin is t* = k_max = 1e-7,
    # below eps = 9.81e-6, so infeasible; the margin reported never exceeds t*.
    lmi = doc["lmi"]
    assert lmi["outcome"] == "infeasible"
    t = float(lmi["reason"].split(" is t = ")[1].split()[0])
    assert t <= 1e-7 * (1 + 1e-9), lmi["reason"]
    assert lmi["min_eig_verified"] <= 1e-7 * (1 + 1e-9)


def test_multi_gain_probe_is_twice_the_least_gains() -> None:
    # Without gains in the file the probe of several gains is twice the LMI's least-effort
    # gains; for the cable robot those are k1 = eps, k2 = eps/4 (eps = 9.81e-6, see
    # tests/golden_noise.py), so the probe is (2 eps, eps/2). The oracle's linearization
    # there: the z swing is undamped (marginal) and eta is exact, so a pass.
    eps = 9.81e-6
    code, doc = check_json(DATA / "cable_robot_nogains.yaml")
    probe = doc["linearization"]["gains"]
    assert probe["k1"] == pytest.approx(2 * eps, rel=1e-3) and probe["k2"] == pytest.approx(eps / 2, rel=1e-3)
    o = build(DATA / "cable_robot_nogains.yaml")
    lin = o.linearize({"k1": sp.Rational(2 * 981, 10**8), "k2": sp.Rational(981, 2 * 10**8)})
    assert lin.verdict == doc["linearization"]["verdict"] == "marginal"
    assert o.eta_exact and code == 0 and doc["verdict"] == "pass"
