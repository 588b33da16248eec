"""Tests of idapbc_cli.analysis.closed_loop against hand derivations and second methods.

Every expected figure is derived here independently: by hand (1-DOF, cable
robot, Pendubot beta from the paper), by sympy (Jacobians, characteristic
polynomials, Hurwitz determinants), by a finite-difference Jacobian of the
full nonlinear closed loop written out below, or by numpy's eigen-solver.
"""

from __future__ import annotations

import cmath
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from idapbc_cli.analysis.check import run_check
from idapbc_cli.analysis.closed_loop import (
    ClosedLoopError,
    Stability,
    assess,
    eta_jacobian,
    eta_skew,
    linearize,
    scan_hurwitz,
)
from idapbc_cli.base.errors import IdapbcError, UsageError

# ----------------------------------------------------------------------------- helpers


def hurwitz_by_routh(A: np.ndarray) -> bool:
    """Hurwitz test of the characteristic polynomial (leading Hurwitz minors > 0)."""
    a = np.poly(A)  # a[0] s^N + a[1] s^(N-1) + ... + a[N], a[0] = 1
    N = len(a) - 1
    if np.any(a[1:] <= 0):
        return False
    Hm = np.zeros((N, N))
    for i in range(N):
        for j in range(N):
            idx = 2 * j - i + 1  # Hurwitz matrix entry H[i, j] = a_{2j - i + 1}
            if 0 <= idx <= N:
                Hm[i, j] = a[idx]
    return all(np.linalg.det(Hm[:r, :r]) > 0 for r in range(1, N + 1))


def match_eigenvalues(x: list[complex], y: list[complex]) -> list[tuple[complex, complex]]:
    """Pair two spectra greedily by nearest distance."""
    rest = list(y)
    pairs = []
    for z in x:
        w = min(rest, key=lambda v: abs(v - z))
        rest.remove(w)
        pairs.append((z, w))
    return pairs


# ----------------------------------------------------------------------------- 1-DOF


@pytest.mark.parametrize(
    ("Mv", "Mdv", "k", "c"),
    [(1.0, 1.0, 4.0, 1.0), (1.0, 1.0, 1.0, 5.0), (2.0, 3.0, 7.0, 0.5)],
)
def test_one_dof_fully_actuated_matches_hand_roots(Mv: float, Mdv: float, k: float, c: float):
    # n = m = 1, no unactuated direction: Gperp and Jg are 0 x 1, D = 0.
    A = linearize([[Mv]], [[Mdv]], [[1.0]], np.zeros((0, 1)), np.zeros((0, 1)), [[k]], [[c]])
    # By hand: q' = p/M, p' = -(Md/M) k q - (c/Md) p, so
    # s^2 + (c/Md) s + k Md/M^2 = 0 (for M = Md = 1: s^2 + c s + k = 0).
    b, q0 = c / Mdv, k * Mdv / Mv**2
    disc = cmath.sqrt(b * b - 4 * q0)
    roots = [(-b + disc) / 2, (-b - disc) / 2]
    lin = assess(A, {"k": k}, [[c]])
    assert lin.verdict is Stability.HURWITZ
    for z, w in match_eigenvalues(list(lin.eigenvalues), roots):
        assert abs(z - w) <= 1e-12 * max(1.0, abs(w))
    assert lin.max_real_part == pytest.approx(max(r.real for r in roots), rel=1e-12)
    assert hurwitz_by_routh(A)


def test_one_dof_without_damping_is_marginal():
    A = linearize([[1.0]], [[1.0]], [[1.0]], np.zeros((0, 1)), np.zeros((0, 1)), [[9.0]], [[0.0]])
    lin = assess(A, {"k": 9.0}, [[0.0]])
    assert lin.verdict is Stability.MARGINAL
    assert sorted(z.imag for z in lin.eigenvalues) == pytest.approx([-3.0, 3.0], rel=1e-14)


@pytest.mark.parametrize(
    ("d", "expected"),
    [
        (1e-20, Stability.HURWITZ),  # Re = -5e-21, far above the 1e-25 zero band
        (1e-30, Stability.MARGINAL),  # Re = -5e-31, inside the band
        (-1e-20, Stability.UNSTABLE),  # Re = +5e-21
        (0.0, Stability.MARGINAL),
    ],
)
def test_sign_decided_at_high_precision(d: float, expected: Stability):
    # s^2 + d s + 1: Re = -d/2 exactly (|d| < 2).  float64 eig cannot be trusted
    # to 1e-20 in general; the 50-digit solve must still get the sign right.
    A = np.array([[0.0, 1.0], [-1.0, -d]])
    lin = assess(A, {}, [[1.0]])
    assert lin.verdict is expected
    if d != 0.0:
        assert lin.max_real_part == pytest.approx(-d / 2, rel=1e-10)


def test_linearization_record_is_json_ready_and_sorted():
    A = np.diag([-3.0, 1.0, -2.0])
    lin = assess(A, {"k": 2}, [[1, 0], [0, 2]])
    d = lin.as_dict()
    # figures: check's closed-loop figures (issue 19), None for a bare assess() record
    assert set(d) == {"gains", "Kv", "max_real_part", "eigenvalues", "verdict", "figures"}
    assert d["figures"] is None
    assert d["eigenvalues"] == [[1.0, 0.0], [-2.0, 0.0], [-3.0, 0.0]]
    assert d["verdict"] == "unstable"
    assert d["gains"] == {"k": 2.0} and d["Kv"] == [[1.0, 0.0], [0.0, 2.0]]
    assert json.loads(json.dumps(d)) == d


def test_singular_and_non_finite_inputs_are_user_errors():
    with pytest.raises(ClosedLoopError):
        linearize(
            [[1.0, 1.0], [1.0, 1.0]],
            np.eye(2),
            [[1.0], [0.0]],
            [[0.0, 1.0]],
            [[0.0, 0.0]],
            np.eye(2),
            [[1.0]],
        )
    with pytest.raises(IdapbcError):
        assess([[0.0, math.nan], [1.0, 0.0]], {}, [[1.0]])
    with pytest.raises(ValueError):
        linearize(
            np.eye(2),
            np.eye(2),
            [[1.0], [0.0]],
            [[0.0, 1.0, 0.0]],
            [[0.0, 0.0]],
            np.eye(2),
            [[1.0]],
        )


# ----------------------------------------------------------------------------- cable robot


CABLE = {"b": 2, "xd": 1, "yd": -1, "m": 1, "g": sp.Rational(981, 100)}


def cable_robot_at_qd() -> dict[str, np.ndarray]:
    """G, Gperp, Jg of the paper's IV.A cable robot at q_d, derived with sympy."""
    x, y, z = sp.symbols("x y z", real=True)
    b, m, g = CABLE["b"], CABLE["m"], CABLE["g"]
    l1 = sp.sqrt(x**2 + y**2 + z**2)
    l2 = sp.sqrt((x - b) ** 2 + y**2 + z**2)
    g1 = sp.Matrix([x / l1, y / l1, z / l1])
    g2 = sp.Matrix([(x - b) / l2, y / l2, z / l2])
    G = sp.Matrix.hstack(g1, g2)
    Gp = g1.cross(g2).T  # 1 x 3, annihilates both cable directions
    assert sp.simplify(Gp * G) == sp.zeros(1, 2)
    V = m * g * y
    gradV = sp.Matrix([sp.diff(V, s) for s in (x, y, z)])
    Jg = (Gp * gradV).jacobian([x, y, z])
    at = {x: CABLE["xd"], y: CABLE["yd"], z: 0}
    # q_d is an equilibrium: the unactuated gravity vanishes there.
    assert (Gp * gradV).subs(at)[0] == 0
    f = lambda e: np.array(e.subs(at).evalf(30).tolist(), dtype=float)  # noqa: E731
    return {"G": f(G), "Gperp": f(Gp), "Jg": f(Jg)}


def test_cable_robot_beta_and_marginal_linearization():
    d = cable_robot_at_qd()
    m, g, yd = float(CABLE["m"]), float(CABLE["g"]), float(CABLE["yd"])
    # At z = 0 the null direction of G^T is e3.
    gp = d["Gperp"][0]
    assert abs(gp[0]) + abs(gp[1]) == 0.0 and gp[2] != 0.0
    M = Md = m * np.eye(3)
    J = eta_jacobian(M, Md, d["Gperp"], d["Jg"])
    # Paper IV.A: beta = diag(0, 0, -m g y_d / (y_d^2 + z_d^2)) with z_d = 0.
    beta = (J + J.T) / 2
    np.testing.assert_allclose(beta, np.diag([0.0, 0.0, -m * g * yd / yd**2]), atol=1e-12)
    assert eta_skew(J) <= 1e-12

    k1, k2 = 3.0, 5.0
    H = np.diag([k1, 4 * k2 * yd**2, 0.0])
    Kv = np.eye(2)
    A = linearize(M, Md, d["G"], d["Gperp"], d["Jg"], H, Kv)
    lin = assess(A, {"k1": k1, "k2": k2}, Kv)
    assert lin.verdict is Stability.MARGINAL
    # By hand: the z swing decouples, m z'' = (m g / y_d) z, undamped at
    # omega = sqrt(g / |y_d|); x, y are damped through the cables.
    omega = math.sqrt(g / abs(yd))
    on_axis = [z for z in lin.eigenvalues if abs(z.real) < 1e-9]
    assert sorted(z.imag for z in on_axis) == pytest.approx([-omega, omega], rel=1e-12)
    off_axis = [z for z in lin.eigenvalues if abs(z.real) >= 1e-9]
    assert len(off_axis) == 4 and all(z.real < -1e-3 for z in off_axis)
    assert not hurwitz_by_routh(A)


def test_unmatched_term_invariant_under_rescaling_gperp():
    d = cable_robot_at_qd()
    args = (np.eye(3), 2 * np.eye(3), d["G"])
    H, Kv = np.diag([1.0, 2.0, 0.0]), np.eye(2)
    A1 = linearize(*args, d["Gperp"], d["Jg"], H, Kv)
    # G_perp -> t G_perp scales Jg by t at q_d (G_perp grad V vanishes there).
    A2 = linearize(*args, -7.5 * d["Gperp"], -7.5 * d["Jg"], H, Kv)
    np.testing.assert_allclose(A1, A2, rtol=1e-13, atol=1e-13)


# ----------------------------------------------------------------------------- Pendubot

C1, C2, C3, C5, GRAV = 4.0, 1.0, 1.5, 2.0, 10.0
MD_INV = np.array([[1.0, -5.0], [-5.0, 27.0]])
MD = np.linalg.inv(MD_INV)
GP = np.array([[0.0, 1.0]])
GIN = np.array([[1.0], [0.0]])


def pendubot_M(q2: float) -> np.ndarray:
    c = math.cos(q2)
    return np.array([[C1 + C2 + 2 * C3 * c, C2 + C3 * c], [C2 + C3 * c, C2]])


def pendubot_Jg() -> np.ndarray:
    """d(dV/dq2)/dq at q = 0, by sympy (c4 drops out)."""
    q1, q2, c4 = sp.symbols("q1 q2 c4")
    V = c4 * GRAV * sp.cos(q1) + C5 * GRAV * sp.cos(q1 + q2)
    row = sp.Matrix([sp.diff(V, q2)]).jacobian([q1, q2]).subs({q1: 0, q2: 0})
    return np.array(row.tolist(), dtype=float)


def z_inv(q: np.ndarray) -> float:
    return q[0] + 8 / 9 * math.log(1 / math.cos(q[1]) + math.tan(q[1])) - q[1] / 3


def grad_z(q: np.ndarray) -> np.ndarray:
    return np.array([1.0, 8 / 9 / math.cos(q[1]) - 1 / 3])


ALPHA = np.outer(grad_z(np.zeros(2)), grad_z(np.zeros(2)))
K_STAR = 16900 / (25 / 81 * -550 + 1 * -290 - 2 * 5 / 9 * -420)  # bound (15), = 2444.46


def pendubot_A(k: float, kv: float = 1.0) -> np.ndarray:
    return linearize(pendubot_M(0.0), MD, GIN, GP, pendubot_Jg(), k * ALPHA, [[kv]])


def test_pendubot_beta_is_the_papers():
    Jg = pendubot_Jg()
    np.testing.assert_allclose(Jg, [[-C5 * GRAV, -C5 * GRAV]])
    J = eta_jacobian(pendubot_M(0.0), MD, GP, Jg)
    np.testing.assert_allclose((J + J.T) / 2, [[-550.0, -420.0], [-420.0, -290.0]], rtol=1e-13)
    # By hand: J = M Md^-1 e2 Jg = (27.5, 14.5)^T (-20, -20); (J12 - J21)/2 = -130.
    assert eta_skew(J) == pytest.approx(130 * math.sqrt(2), rel=1e-13)
    assert K_STAR == pytest.approx(2444.46, abs=0.01)


def test_pendubot_invariant_solves_the_homogeneous_pde():
    assert grad_z(np.zeros(2)) == pytest.approx([1.0, 5 / 9], rel=1e-15)
    q1, q2 = sp.symbols("q1 q2", real=True)
    c3 = sp.Rational(3, 2)
    M = sp.Matrix([[5 + 2 * c3 * sp.cos(q2), 1 + c3 * sp.cos(q2)], [1 + c3 * sp.cos(q2), 1]])
    Md = sp.Matrix([[1, -5], [-5, 27]]).inv()
    z = q1 + sp.Rational(8, 9) * sp.log(sp.sec(q2) + sp.tan(q2)) - q2 / 3
    gz = sp.Matrix([sp.diff(z, q1), sp.diff(z, q2)])
    # G_perp Md M^-1 grad z = 0 identically (adj M in place of M^-1: det M > 0).
    assert sp.simplify((sp.Matrix([[0, 1]]) * Md * M.adjugate() * gz)[0]) == 0


def pendubot_closed_loop(x: np.ndarray, k: float, kv: float) -> np.ndarray:
    """Full nonlinear closed loop: plant (1) with control law (3), constant Md, J2 = 0."""
    q, p = x[:2], x[2:]
    M = pendubot_M(q[1])
    Minv = np.linalg.inv(M)
    s = math.sin(q[1])
    dM_dq2 = np.array([[-2 * C3 * s, -C3 * s], [-C3 * s, 0.0]])
    v = Minv @ p
    # grad_q of 1/2 p^T M^-1 p = -1/2 v^T (dM/dq_j) v (M depends on q2 only).
    grad_kin = np.array([0.0, -0.5 * v @ dM_dq2 @ v])
    c4 = 3.0  # any value: q_d = 0 is an equilibrium for every c4
    grad_V = np.array(
        [
            -c4 * GRAV * math.sin(q[0]) - C5 * GRAV * math.sin(q[0] + q[1]),
            -C5 * GRAV * math.sin(q[0] + q[1]),
        ]
    )
    grad_H = grad_kin + grad_V
    grad_Hd = k * (z_inv(q) - z_inv(np.zeros(2))) * grad_z(q)  # Md constant
    G = GIN
    u = np.linalg.solve(G.T @ G, G.T @ (grad_H - MD @ Minv @ grad_Hd)) - kv * G.T @ MD_INV @ p
    return np.concatenate([Minv @ p, -grad_H + G @ u])


@pytest.mark.parametrize(("factor", "kv"), [(1.01, 1.0), (2.0, 0.7)])
def test_pendubot_linearize_matches_finite_difference_jacobian(factor: float, kv: float):
    # Central differences with h = 1e-6: truncation ~ h^2 |f'''| and rounding
    # ~ eps |f| / h stay near 2e-11 of ||A_cl|| (6e2 to 1e3 here), so plain
    # finite differences suffice (no sympy Jacobian needed).
    k = factor * K_STAR
    x0 = np.zeros(4)
    assert np.all(pendubot_closed_loop(x0, k, kv) == 0.0)
    h = 1e-6
    cols = []
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        cols.append(
            (pendubot_closed_loop(x0 + e, k, kv) - pendubot_closed_loop(x0 - e, k, kv)) / (2 * h)
        )
    A_fd = np.column_stack(cols)
    A = pendubot_A(k, kv)
    assert np.linalg.norm(A_fd - A) <= 1e-8 * np.linalg.norm(A)


def test_pendubot_is_unstable_above_bound_15_for_every_gain():
    # Exact characteristic polynomial of A_cl(k, c) with sympy; for the quartic
    # s^4 + a1 s^3 + a2 s^2 + a3 s + a4 the third Hurwitz determinant is
    # a1 a2 a3 - a3^2 - a1^2 a4.  It comes out as -96000 c^2 / 49 < 0: no k > 0
    # and no Kv = c > 0 makes the linearization Hurwitz.
    k, c = sp.symbols("k c", positive=True)
    Ms = sp.Matrix([[8, sp.Rational(5, 2)], [sp.Rational(5, 2), 1]])
    Mdi = sp.Matrix([[1, -5], [-5, 27]])
    a = sp.Matrix([1, sp.Rational(5, 9)])
    D = sp.Matrix([[0, 0], [-20, -20]])
    Gs = sp.Matrix([[1], [0]])
    A = sp.BlockMatrix(
        [[sp.zeros(2), Ms.inv()], [-(Mdi.inv() * Ms.inv() * k * a * a.T + D), -Gs * c * Gs.T * Mdi]]
    ).as_explicit()
    a0, a1, a2, a3, a4 = A.charpoly().all_coeffs()
    assert a0 == 1
    delta3 = sp.simplify(a1 * a2 * a3 - a3**2 - a1**2 * a4)
    assert sp.simplify(delta3 + sp.Rational(96000, 49) * c**2) == 0

    # The numeric A_cl agrees with the exact one.
    for kk, cc in [(1.01 * K_STAR, 1.0), (3e4, 2.5)]:
        exact = np.array(A.subs({k: kk, c: cc}).evalf(30).tolist(), dtype=float)
        np.testing.assert_allclose(pendubot_A(kk, cc), exact, rtol=1e-13, atol=1e-10)

    for factor in (1.01, 2.0, 10.0):
        kk = factor * K_STAR
        Acl = pendubot_A(kk)
        lin = assess(Acl, {"k": kk}, [[1.0]])
        assert lin.verdict is Stability.UNSTABLE
        assert not hurwitz_by_routh(Acl)
        # mpmath and numpy spectra agree to 1e-8 relative.
        ref = [complex(w) for w in np.linalg.eigvals(Acl)]
        for z, w in match_eigenvalues(list(lin.eigenvalues), ref):
            assert abs(z - w) <= 1e-8 * max(1.0, abs(w))
        assert lin.max_real_part > 0


def test_pendubot_scan_finds_no_hurwitz_gain():
    res = scan_hurwitz(lambda kk: pendubot_A(kk), 1.0, 1e7, points=30)
    assert res.intervals == ()
    assert res.unconfirmed == ()
    assert res.describe() == "none found in [1, 1e7]"


# ----------------------------------------------------------------------------- scan


def two_dof_hanging_design(k: float, c: float = 0.8, g0: float = 3.0) -> np.ndarray:
    """M = Md = I, G = e1, stabilizing gravity on q2, alpha = (1,1)(1,1)^T.

    By hand: s^4 + c s^3 + (2k + g0) s^2 + c (k + g0) s + k g0, whose third
    Hurwitz determinant is c^2 k^2 > 0: Hurwitz for every k > 0.
    """
    a = np.array([1.0, 1.0])
    return linearize(
        np.eye(2), np.eye(2), [[1.0], [0.0]], [[0.0, 1.0]], [[0.0, g0]], k * np.outer(a, a), [[c]]
    )


def test_scan_interval_for_all_positive_gains_touches_both_bounds():
    res = scan_hurwitz(two_dof_hanging_design, 1e-2, 1e4, points=25)
    assert len(res.intervals) == 1
    iv = res.intervals[0]
    assert (iv.lo, iv.hi) == (1e-2, 1e4)
    assert iv.lo_at_bound and iv.hi_at_bound and iv.confirmed
    for k in (1e-2, 1.0, 1e4):
        assert hurwitz_by_routh(two_dof_hanging_design(k))
    assert json.loads(json.dumps(res.as_dict()))["intervals"][0]["hi_at_bound"] is True


def test_scan_threshold_interval_touches_upper_bound():
    # s^2 + 0.5 s + (k - 5): Hurwitz exactly for k > 5.
    def build(k: float) -> np.ndarray:
        return np.array([[0.0, 1.0], [-(k - 5.0), -0.5]])

    res = scan_hurwitz(build, 1.0, 1e6, points=40)
    assert len(res.intervals) == 1
    iv = res.intervals[0]
    assert not iv.lo_at_bound and iv.hi_at_bound
    assert iv.lo == pytest.approx(5.0, rel=1e-9) and iv.lo > 5.0
    assert iv.hi == 1e6
    assert res.describe().startswith("hurwitz for k in (5, 1e6]")


def test_scan_refines_both_interior_endpoints():
    # s^2 + (20 - k) s + (k - 5): Hurwitz exactly for 5 < k < 20.
    def build(k: float) -> np.ndarray:
        return np.array([[0.0, 1.0], [-(k - 5.0), -(20.0 - k)]])

    res = scan_hurwitz(build, 1.0, 1e3, points=30, gain="k1")
    assert len(res.intervals) == 1
    iv = res.intervals[0]
    assert iv.lo == pytest.approx(5.0, rel=1e-9) and iv.hi == pytest.approx(20.0, rel=1e-9)
    assert not (iv.lo_at_bound or iv.hi_at_bound)
    assert res.describe() == "hurwitz for k1 in (5, 20)"


def test_scan_marginal_family_has_no_interval():
    # Undamped oscillator: float64 may see +-1e-16; the 50-digit verdict is marginal.
    build: Callable[[float], np.ndarray] = lambda k: np.array([[0.0, 1.0], [-k, 0.0]])  # noqa: E731
    res = scan_hurwitz(build, 1.0, 1e3, points=15)
    assert res.intervals == () and res.unconfirmed == ()


@pytest.mark.parametrize(("lo", "hi", "points"), [(0.0, 1.0, 10), (2.0, 1.0, 10), (1.0, 2.0, 1)])
def test_scan_rejects_bad_ranges(lo: float, hi: float, points: int):
    with pytest.raises(UsageError):
        scan_hurwitz(lambda k: np.eye(2), lo, hi, points=points)


# ----------------------------------------------------------------------------- Acrobot, IWP


def _closed_loop(
    x: np.ndarray,
    M_of: Callable[[np.ndarray], np.ndarray],
    dM_of: Callable[[np.ndarray], list[np.ndarray]],
    grad_V: Callable[[np.ndarray], np.ndarray],
    G: np.ndarray,
    Md: np.ndarray,
    a: np.ndarray,
    k: float,
    kv: float,
) -> np.ndarray:
    """Plant (1) under law (3) with constant M_d, J2 = 0 and V_dh = k/2 (a . (q - q_d))^2."""
    n = len(a)
    q, p = x[:n], x[n:]
    M = M_of(q)
    Minv = np.linalg.inv(M)
    v = Minv @ p
    grad_H = np.array([-0.5 * v @ dMj @ v for dMj in dM_of(q)]) + grad_V(q)
    grad_Hd = k * (a @ q) * a
    u = np.linalg.solve(G.T @ G, G.T @ (grad_H - Md @ Minv @ grad_Hd)) - kv * G.T @ np.linalg.inv(Md) @ p
    return np.concatenate([Minv @ p, -grad_H + G @ u])


def _acrobot() -> dict:
    # systems/acrobot.yaml: c1 = 4, c2 = 1, c3 = 3/2, c4 = 3, c5 = 2, g = 9.81; mu = -1/3,
    # a2 = mu a1/(1 + 2 mu) = -1, so M_d = [[1, -1], [-1, 2]] and z = q1 + q2/3.
    c1, c2, c3, c4, c5, g = 4.0, 1.0, 1.5, 3.0, 2.0, 9.81

    def M_of(q: np.ndarray) -> np.ndarray:
        c = math.cos(q[1])
        return np.array([[c1 + c2 + 2 * c3 * c, c2 + c3 * c], [c2 + c3 * c, c2]])

    def dM_of(q: np.ndarray) -> list[np.ndarray]:
        s = math.sin(q[1])
        return [np.zeros((2, 2)), np.array([[-2 * c3 * s, -c3 * s], [-c3 * s, 0.0]])]

    def grad_V(q: np.ndarray) -> np.ndarray:
        s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
        return np.array([-c4 * g * s1 - c5 * g * s12, -c5 * g * s12])

    return {
        "file": "acrobot.yaml", "M_of": M_of, "dM_of": dM_of, "grad_V": grad_V,
        "G": np.array([[0.0], [1.0]]), "Gp": np.array([[1.0, 0.0]]),
        "Md": np.array([[1.0, -1.0], [-1.0, 2.0]]), "a": np.array([1.0, 1 / 3]),
        # Jg = grad(dV/dq1) at 0 = (-(c4 + c5) g, -c5 g)
        "Jg": np.array([[-(c4 + c5) * g, -c5 * g]]),
        "k": 2 * 432621 / 200,  # the probe: twice the bound (15)
    }


def _inertia_wheel() -> dict:
    # systems/inertia_wheel.yaml: M = diag(1, 1/10), V = 10 (cos q1 - 1), G = (-1, 1)^T,
    # G_perp = (1, 1), M_d = [[1, -2], [-2, 5]], z = q2 + 30 q1.
    def grad_V(q: np.ndarray) -> np.ndarray:
        return np.array([-10.0 * math.sin(q[0]), 0.0])

    return {
        "file": "inertia_wheel.yaml", "M_of": lambda q: np.diag([1.0, 0.1]),
        "dM_of": lambda q: [np.zeros((2, 2)), np.zeros((2, 2))], "grad_V": grad_V,
        "G": np.array([[-1.0], [1.0]]), "Gp": np.array([[1.0, 1.0]]),
        "Md": np.array([[1.0, -2.0], [-2.0, 5.0]]), "a": np.array([30.0, 1.0]),
        # G_perp grad V = -10 sin q1: Jg = (-10, 0)
        "Jg": np.array([[-10.0, 0.0]]),
        "k": 2 * 9 / 160,
    }


@pytest.mark.parametrize("design", [_acrobot, _inertia_wheel], ids=["acrobot", "inertia_wheel"])
@pytest.mark.parametrize("kv", [1.0, 0.3])
def test_linearize_matches_finite_difference_jacobian_acrobot_and_wheel(
    design: Callable[[], dict], kv: float
) -> None:
    # As for the Pendubot: central differences (h = 1e-6) of the nonlinear closed loop
    # written above, against linearize() on the hand matrices at q_d.
    d = design()
    k = d["k"]
    args = (d["M_of"], d["dM_of"], d["grad_V"], d["G"], d["Md"], d["a"], k, kv)
    x0 = np.zeros(4)
    assert np.all(_closed_loop(x0, *args) == 0.0)
    h = 1e-6
    cols = []
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        cols.append((_closed_loop(x0 + e, *args) - _closed_loop(x0 - e, *args)) / (2 * h))
    A_fd = np.column_stack(cols)
    A = linearize(d["M_of"](x0[:2]), d["Md"], d["G"], d["Gp"], d["Jg"], k * np.outer(d["a"], d["a"]), [[kv]])
    assert np.linalg.norm(A_fd - A) <= 1e-7 * np.linalg.norm(A)
    if kv == 1.0:
        # The tool, from the system file, linearizes at the same probe: same spectrum.
        r = run_check(Path(__file__).resolve().parents[1] / "systems" / d["file"])
        assert r.linearization is not None
        assert r.linearization.gains["k"] == pytest.approx(k, rel=1e-12)
        ref = [complex(w) for w in np.linalg.eigvals(A_fd)]
        for z, w in match_eigenvalues(list(r.linearization.eigenvalues), ref):
            assert abs(z - w) <= 1e-6 * max(1.0, abs(w))
        assert r.linearization.verdict is Stability.UNSTABLE
        assert not hurwitz_by_routh(A_fd)
