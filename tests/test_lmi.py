"""Tests of idapbc_cli.analysis.lmi against figures derived by hand or from the paper.

Every expected number here comes from a closed form (diagonal LMIs, the one-gain
2x2 bound of docs/method.md, the 2x2 eigenvalue formula), never from the code under test.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from typing import Any

import numpy as np
import pytest

import idapbc_cli.analysis.lmi as lmi
from idapbc_cli.analysis.lmi import LmiOutcome, LmiProblem, Objective, per_gain_infimum, solve_lmi

EPS_REL = lmi.DEFAULT_MARGIN_REL


def diag(*v: float) -> np.ndarray:
    return np.diag(np.array(v, dtype=float))


def e_outer(i: int, n: int, scale: float = 1.0) -> np.ndarray:
    m = np.zeros((n, n))
    m[i, i] = scale
    return m


def lam_min_2x2(m: np.ndarray) -> float:
    """Smallest eigenvalue of a symmetric 2x2 matrix by the closed form."""
    tr = m[0, 0] + m[1, 1]
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    return float((tr - math.sqrt(tr * tr - 4 * det)) / 2)


# --------------------------------------------------------------------------- the paper's Pendubot
A1, A2, A3 = 1.0, 5 / 9, 25 / 81
B1, B2, B3 = -550.0, -420.0, -290.0
PEND_ALPHA = np.array([[A1, A2], [A2, A3]])
PEND_BETA = np.array([[B1, B2], [B2, B3]])


def rho(b1: float, b2: float, b3: float) -> float:
    return A1 * b3 + A3 * b1 - 2 * A2 * b2


def pendubot_eps() -> float:
    """eps = margin_rel * ||beta||_2 from the closed-form eigenvalues of beta."""
    tr, det = B1 + B3, B1 * B3 - B2 * B2
    root = math.sqrt(tr * tr - 4 * det)
    norm = max(abs((tr + root) / 2), abs((tr - root) / 2))
    return EPS_REL * max(1.0, norm)


def pendubot_bound(eps: float = 0.0) -> float:
    """Exact one-gain bound (15), case A1, for beta - eps*I."""
    b1, b3 = B1 - eps, B3 - eps
    r = rho(b1, B2, b3)
    assert r > 0
    bound = (B2 * B2 - b1 * b3) / r
    assert bound > max(-b1 / A1, -b3 / A3)  # the (15) maximum is the det term here
    return bound


def test_pendubot_rho_and_bound_match_paper() -> None:
    assert rho(B1, B2, B3) == pytest.approx(6.913580246913, rel=1e-12)
    assert pendubot_bound() == pytest.approx(2444.46, abs=0.01)


def test_pendubot_min_gain_matches_exact_bound() -> None:
    k_star = 16900 / rho(B1, B2, B3)
    eps = pendubot_eps()
    res = solve_lmi([PEND_ALPHA], PEND_BETA)
    assert res.outcome is LmiOutcome.FEASIBLE
    assert res.objective is Objective.MIN_GAIN
    assert res.solver == "CLARABEL" and res.status == "optimal"
    assert res.margin == pytest.approx(eps, rel=1e-12)
    assert res.gains is not None and len(res.gains) == 1
    k = res.gains[0]
    # The eps-strict LMI has the exact bound of (15) applied to beta - eps*I ...
    assert k == pytest.approx(pendubot_bound(eps), rel=1e-6)
    # ... which sits above k* by about eps / (w^T alpha w): 1.2e-4 relative here.
    assert k > k_star
    assert k == pytest.approx(k_star, rel=2e-4)
    assert res.min_eig_verified is not None and res.min_eig_verified > 0
    assert res.min_eig_verified == pytest.approx(lam_min_2x2(k * PEND_ALPHA + PEND_BETA), rel=1e-6)
    # one gain: the per-gain infimum is the minimum gain itself
    assert res.per_gain_infimum is not None
    assert res.per_gain_infimum[0] == pytest.approx(pendubot_bound(eps), rel=1e-6)


def test_pendubot_small_margin_approaches_k_star() -> None:
    k_star = 16900 / rho(B1, B2, B3)
    res = solve_lmi([PEND_ALPHA], PEND_BETA, margin_rel=1e-8, with_infimum=False)
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    assert res.gains[0] > k_star
    assert res.gains[0] == pytest.approx(k_star, rel=1e-5)
    assert res.per_gain_infimum is None


def test_pendubot_max_margin_closed_form() -> None:
    # lambda_min(k alpha + beta) is nondecreasing in k (alpha >= 0): the best k is k_max.
    res = solve_lmi([PEND_ALPHA], PEND_BETA, Objective.MAX_MARGIN, k_max=3000, with_infimum=False)
    expected = lam_min_2x2(3000 * PEND_ALPHA + PEND_BETA)
    assert expected > 1.0
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    assert res.gains[0] == pytest.approx(3000, rel=1e-6)
    assert res.min_eig_verified == pytest.approx(expected, rel=1e-6)

    below = solve_lmi([PEND_ALPHA], PEND_BETA, Objective.MAX_MARGIN, k_max=2000)
    expected_below = lam_min_2x2(2000 * PEND_ALPHA + PEND_BETA)
    assert expected_below < 0  # 2000 < k* = 2444.46
    assert below.outcome is LmiOutcome.INFEASIBLE
    assert below.min_eig_verified == pytest.approx(expected_below, rel=1e-6)
    assert below.per_gain_infimum is None


# --------------------------------------------------------------------------- cable robot (IV.A)
def cable_data(m: float = 1.0, g: float = 9.81, y_d: float = -1.0, z_d: float = 0.0):
    alphas = [diag(1, 0, 0), diag(0, 4 * y_d**2, 0)]
    beta = diag(0, 0, -m * g * y_d / (y_d**2 + z_d**2))
    return alphas, beta


def test_cable_robot_feasible_with_infimum_near_zero() -> None:
    alphas, beta = cable_data()
    assert beta[2, 2] == pytest.approx(9.81)
    eps = EPS_REL * 9.81
    res = solve_lmi(alphas, beta)
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    k1, k2 = res.gains
    # C = diag(k1, 4 k2, 9.81) >= eps I: minimum gains k1 = eps, k2 = eps/4
    assert k1 == pytest.approx(eps, abs=1e-8)
    assert k2 == pytest.approx(eps / 4, abs=1e-8)
    assert res.min_eig_verified == pytest.approx(min(k1, 4 * k2, 9.81), rel=1e-9)
    assert res.min_eig_verified is not None and res.min_eig_verified > 0
    # Admissible set of C > 0 is k1 > 0, k2 > 0: infimum 0, not attained, so the
    # eps-strict infimum is reported (eps and eps/4), not the bound 0.0.
    assert res.per_gain_infimum is not None
    inf1, inf2 = res.per_gain_infimum
    assert inf1 is not None and inf2 is not None
    assert 0 < inf1 < 1e-4 and 0 < inf2 < 1e-4
    assert inf1 == pytest.approx(eps, abs=1e-8)
    assert inf2 == pytest.approx(eps / 4, abs=1e-8)


# --------------------------------------------------------------------------- infeasible (Finsler)
def test_infeasible_design() -> None:
    alphas, beta = [diag(1, 0)], diag(1, -1)  # beta on null(alpha) = -1 < 0
    for objective in (Objective.MIN_GAIN, Objective.FEASIBLE):
        res = solve_lmi(alphas, beta, objective)
        assert res.outcome is LmiOutcome.INFEASIBLE, objective
        assert res.status == "infeasible"
        assert res.gains is None and res.per_gain_infimum is None
    # C = diag(k + 1, -1): the best margin over any box is -1
    mm = solve_lmi(alphas, beta, Objective.MAX_MARGIN, k_max=100)
    assert mm.outcome is LmiOutcome.INFEASIBLE
    assert mm.min_eig_verified == pytest.approx(-1.0, rel=1e-6)
    assert per_gain_infimum(alphas, beta) == (None,)


# --------------------------------------------------------------------------- 3x3, two gains
def test_three_by_three_nonzero_infima() -> None:
    alphas = [e_outer(0, 3), e_outer(1, 3)]
    beta = diag(-2, -3, 1)
    eps = EPS_REL * 3  # ||beta||_2 = 3
    # C = diag(k1 - 2, k2 - 3, 1) >= eps I  <=>  k1 >= 2 + eps, k2 >= 3 + eps
    res = solve_lmi(alphas, beta)
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    assert sum(res.gains) == pytest.approx(5 + 2 * eps, rel=1e-8)
    assert res.gains == pytest.approx((2 + eps, 3 + eps), rel=1e-8)
    assert res.per_gain_infimum == pytest.approx((2 + eps, 3 + eps), rel=1e-8)
    assert per_gain_infimum(alphas, beta) == pytest.approx((2 + eps, 3 + eps), rel=1e-8)
    # FEASIBLE objective: any point of the admissible set
    fe = solve_lmi(alphas, beta, Objective.FEASIBLE, with_infimum=False)
    assert fe.outcome is LmiOutcome.FEASIBLE and fe.gains is not None
    assert fe.gains[0] > 2 and fe.gains[1] > 3


def test_coupled_min_gain_by_am_gm() -> None:
    # Leading block [[k1 - 1, 1], [1, k2 - 1]] >= eps I  <=>  u v >= 1 with
    # u = k1 - 1 - eps, v = k2 - 1 - eps > 0; min u + v = 2 at u = v = 1.
    beta = np.zeros((3, 3))
    beta[:2, :2] = [[-1, 1], [1, -1]]
    beta[2, 2] = 1
    eps = EPS_REL * 2  # eigenvalues of beta: 0, -2, 1
    res = solve_lmi([e_outer(0, 3), e_outer(1, 3)], beta)
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    assert res.gains == pytest.approx((2 + eps, 2 + eps), rel=1e-6)


def test_positive_beta_infimum_is_the_bound() -> None:
    res = solve_lmi([e_outer(0, 3), e_outer(1, 3)], np.eye(3))
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    assert res.gains == pytest.approx((0.0, 0.0), abs=1e-9)
    assert res.per_gain_infimum == (0.0, 0.0)  # exactly the nonnegativity bound


def test_infimum_at_the_bound_for_one_gain_only() -> None:
    # C = diag(k1 + 1, k2 - 3, 1) >= eps I: k1 = 0 is admissible (infimum is the bound
    # 0.0, reported exactly), k2 >= 3 + eps.
    eps = EPS_REL * 3
    inf = per_gain_infimum([e_outer(0, 3), e_outer(1, 3)], diag(1, -3, 1))
    assert inf[0] == 0.0
    assert inf[1] == pytest.approx(3 + eps, rel=1e-8)


@pytest.mark.parametrize(("sa", "sb"), [(0.1, 1e3), (1e-6, 1e6)])
def test_badly_scaled_rotated_design(sa: float, sb: float) -> None:
    # alpha ~ sa, beta ~ sb; rotate a diagonal design by an orthogonal Q, which leaves
    # the admissible gains unchanged.  (Unscaled, CLARABEL calls the second one infeasible.)
    q, _ = np.linalg.qr(np.random.default_rng(7).normal(size=(3, 3)))
    alphas = [q @ e_outer(0, 3, sa) @ q.T, q @ e_outer(1, 3, 2 * sa) @ q.T]
    beta = q @ diag(-1.5 * sb, -2.4 * sb, 3 * sb) @ q.T
    eps = EPS_REL * 3 * sb
    expected = ((1.5 * sb + eps) / sa, (2.4 * sb + eps) / (2 * sa))
    res = solve_lmi(alphas, beta)
    assert res.outcome is LmiOutcome.FEASIBLE
    assert res.margin == pytest.approx(eps, rel=1e-9)
    assert res.gains == pytest.approx(expected, rel=1e-7)
    assert res.per_gain_infimum == pytest.approx(expected, rel=1e-7)


def test_max_margin_box_binds() -> None:
    # C = diag(k1 - 2, k2 - 3, 10), 0 <= k <= 5: t = min(k1 - 2, k2 - 3, 10) <= 2 at k2 = 5
    res = solve_lmi(
        [e_outer(0, 3), e_outer(1, 3)], diag(-2, -3, 10), Objective.MAX_MARGIN, k_max=5,
        with_infimum=False,
    )
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    assert res.min_eig_verified == pytest.approx(2.0, rel=1e-7)
    assert res.gains[1] == pytest.approx(5.0, rel=1e-7)
    assert 4.0 - 1e-7 <= res.gains[0] <= 5.0 + 1e-7
    # with k_max = 2.5 the best is min(0.5, -0.5, 10) = -0.5 < 0
    low = solve_lmi(
        [e_outer(0, 3), e_outer(1, 3)], diag(-2, -3, 10), Objective.MAX_MARGIN, k_max=2.5
    )
    assert low.outcome is LmiOutcome.INFEASIBLE
    assert low.min_eig_verified == pytest.approx(-0.5, rel=1e-7)


def test_free_gains_unbounded() -> None:
    # C = diag(1 + k1 + 2 k2, 1): with free gains k1 -> -inf as k2 -> +inf, and the sum
    # k1 + k2 = c - k2 is unbounded below.
    alphas, beta = [diag(1, 0), diag(2, 0)], np.eye(2)
    assert per_gain_infimum(alphas, beta, nonnegative=False) == (-math.inf, -math.inf)
    res = solve_lmi(alphas, beta, nonnegative=False)
    assert res.outcome is LmiOutcome.FEASIBLE and res.gains is not None
    assert res.status == "unbounded" and "unbounded" in res.reason
    assert 1 + res.gains[0] + 2 * res.gains[1] > 0
    d = res.as_dict()
    assert d["per_gain_infimum"] == ["-inf", "-inf"]
    json.dumps(d, allow_nan=False)


def test_as_dict_is_json_ready() -> None:
    res = solve_lmi([e_outer(0, 3), e_outer(1, 3)], diag(-2, -3, 1))
    d = res.as_dict()
    assert set(d) == {
        "objective", "status", "solver", "gains", "margin", "min_eig_verified",
        "per_gain_infimum", "outcome", "reason",
    }
    assert d["outcome"] == "feasible" and d["objective"] == "min_gain"
    back = json.loads(json.dumps(d, allow_nan=False))
    assert back["gains"] == list(res.gains or ())


# --------------------------------------------------------------------------- solver failures
def test_solver_error_on_both_solvers_is_inconclusive(monkeypatch: pytest.MonkeyPatch) -> None:
    from cvxpy.error import SolverError

    calls: list[str] = []

    def failing(problem: Any, solver: str) -> str:
        calls.append(solver)
        raise SolverError(f"mocked failure of {solver}")

    monkeypatch.setattr(lmi, "_call_solver", failing)
    res = solve_lmi([e_outer(0, 3), e_outer(1, 3)], diag(-2, -3, 1))
    assert calls == ["CLARABEL", "SCS"]
    assert res.outcome is LmiOutcome.INCONCLUSIVE
    assert res.gains is None and res.per_gain_infimum is None
    assert "mocked failure of SCS" in res.reason
    assert per_gain_infimum([e_outer(0, 3), e_outer(1, 3)], diag(-2, -3, 1)) == (None, None)


def test_inaccurate_status_on_both_is_inconclusive(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lmi, "_call_solver", lambda problem, solver: "optimal_inaccurate")
    res = solve_lmi([PEND_ALPHA], PEND_BETA)
    assert res.outcome is LmiOutcome.INCONCLUSIVE
    assert res.status == "optimal_inaccurate" and res.solver == "SCS"


def test_clarabel_inaccurate_falls_back_to_scs(monkeypatch: pytest.MonkeyPatch) -> None:
    real = lmi._call_solver
    calls: list[str] = []

    def flaky(problem: Any, solver: str) -> str:
        calls.append(solver)
        return "user_limit" if solver == "CLARABEL" else real(problem, solver)

    monkeypatch.setattr(lmi, "_call_solver", flaky)
    eps = EPS_REL * 3
    res = solve_lmi([e_outer(0, 3), e_outer(1, 3)], diag(-2, -3, 1))
    assert calls[:2] == ["CLARABEL", "SCS"]
    assert res.solver == "SCS" and res.outcome is LmiOutcome.FEASIBLE
    assert res.gains == pytest.approx((2 + eps, 3 + eps), rel=1e-7)


def test_optimal_with_failing_gains_is_inconclusive(monkeypatch: pytest.MonkeyPatch) -> None:
    def lying(problem: Any, solver: str) -> str:
        for v in problem.variables():
            v.value = np.zeros(v.shape)
        return "optimal"

    monkeypatch.setattr(lmi, "_call_solver", lying)
    res = solve_lmi([PEND_ALPHA], PEND_BETA)
    # k = 0 leaves C = beta, whose smallest eigenvalue is negative
    assert res.outcome is LmiOutcome.INCONCLUSIVE
    assert res.gains == (0.0,)
    assert res.min_eig_verified == pytest.approx(lam_min_2x2(PEND_BETA), rel=1e-9)
    assert "verification" in res.reason

    def lying_margin(problem: Any, solver: str) -> str:
        # claims margin t = 1 (scaled) at k = 0, where C = beta is indefinite
        for v in problem.variables():
            v.value = np.ones(v.shape) if v.name() == "t" else np.zeros(v.shape)
        return "optimal"

    monkeypatch.setattr(lmi, "_call_solver", lying_margin)
    res = solve_lmi([PEND_ALPHA], PEND_BETA, Objective.MAX_MARGIN, k_max=3000)
    assert res.outcome is LmiOutcome.INCONCLUSIVE
    assert res.min_eig_verified == pytest.approx(lam_min_2x2(PEND_BETA), rel=1e-9)

    def empty(problem: Any, solver: str) -> str:
        for v in problem.variables():
            v.value = None
        return "optimal"

    monkeypatch.setattr(lmi, "_call_solver", empty)
    res = solve_lmi([PEND_ALPHA], PEND_BETA, Objective.MAX_MARGIN, k_max=3000)
    assert res.outcome is LmiOutcome.INCONCLUSIVE and res.gains is None


# --------------------------------------------------------------------------- Parameters / DPP
def random_feasible(rng: np.random.Generator) -> tuple[list[np.ndarray], np.ndarray]:
    alphas = [np.outer(v, v) for v in rng.normal(size=(2, 3))]
    beta = rng.normal(size=(3, 3))
    beta = (beta + beta.T) / 2 - 0.5 * np.eye(3)
    return alphas, beta


def test_resolve_matches_fresh_build() -> None:
    rng = np.random.default_rng(3)
    data = [random_feasible(rng) for _ in range(3)]
    data.append(([e_outer(0, 3), e_outer(1, 3)], diag(-2, -3, 1)))
    shared = LmiProblem(3, 2)
    assert shared.problem.is_dpp()
    first = [shared.solve(a, b) for a, b in data]
    again = [shared.solve(a, b) for a, b in reversed(data)][::-1]
    fresh = [LmiProblem(3, 2).solve(a, b) for a, b in data]
    for x, y, z in zip(first, again, fresh, strict=True):
        assert x.outcome is z.outcome and y.outcome is z.outcome
        if z.gains is None:
            assert x.gains is None and y.gains is None
        else:
            assert x.gains == pytest.approx(z.gains, rel=1e-9, abs=1e-12)
            assert y.gains == pytest.approx(z.gains, rel=1e-9, abs=1e-12)
    # the hand case through the shared problem
    assert first[-1].gains == pytest.approx((2 + 3e-6, 3 + 3e-6), rel=1e-8)


def test_every_objective_is_dpp() -> None:
    for objective in Objective:
        for nonnegative in (True, False):
            assert LmiProblem(2, 3, objective, nonnegative=nonnegative).problem.is_dpp()


# --------------------------------------------------------------------------- input checks
def test_input_validation() -> None:
    with pytest.raises(ValueError, match="symmetric"):
        solve_lmi([np.array([[1.0, 1.0], [0.0, 1.0]])], np.eye(2))
    with pytest.raises(ValueError, match="2 x 2"):
        solve_lmi([np.eye(3)], np.eye(2))
    with pytest.raises(ValueError, match="non-finite"):
        solve_lmi([np.eye(2)], np.array([[np.nan, 0], [0, 1]]))
    with pytest.raises(ValueError, match="k_max"):
        solve_lmi([np.eye(2)], np.eye(2), Objective.MAX_MARGIN)
    with pytest.raises(ValueError, match="k_max"):
        solve_lmi([np.eye(2)], np.eye(2), Objective.MAX_MARGIN, k_max=0.0)
    with pytest.raises(ValueError, match="k_max"):
        solve_lmi([np.eye(2)], np.eye(2), k_max=10.0)
    with pytest.raises(ValueError, match="expected 2"):
        LmiProblem(2, 2).solve([np.eye(2)], np.eye(2))
    with pytest.raises(ValueError, match="margin_rel"):
        solve_lmi([np.eye(2)], np.eye(2), margin_rel=0.0)


def test_import_does_not_load_cvxpy() -> None:
    code = "import sys, idapbc_cli.analysis.lmi; print('cvxpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
