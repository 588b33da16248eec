"""Tests of idapbc_cli.analysis.correction: the exactness correction u_C = u - C (q - q_d).

Expected figures are derived here, independently of the module: the Pendubot's
by hand from the paper's numbers (M, M_d and Jg at q_d written out, the one
symmetry equation solved by Lagrange multipliers, rho and (15) by the paper's
formulas); the n = 4 fixture's in the comments of its YAML file; closed-loop
spectra from matrices built here with numpy; random designs by construction.
"""

from __future__ import annotations

import dataclasses
import glob
import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from idapbc_cli.analysis.check import CheckOptions, CheckResult, check_corrected, load_system
from idapbc_cli.analysis.classify import Case, exact_bound, finsler
from idapbc_cli.analysis.closed_loop import Stability, linearize
from idapbc_cli.analysis.condition import ConditionMatrices, condition_matrices
from idapbc_cli.analysis.correction import (
    CorrectionSource,
    CorrectionStatus,
    batched_correction,
    correct,
    corrected_linearization,
    existence_matrix,
    min_norm_correction,
    target_inertia,
    validate_correction,
)
from idapbc_cli.base.errors import UsageError

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = sorted(glob.glob(str(ROOT / "systems" / "*.yaml")))
FIXTURE_4DOF = ROOT / "tests" / "data" / "coupled_4dof_no_correction.yaml"
R = sp.Rational


def cm_of(path: str | Path) -> ConditionMatrices:
    return condition_matrices(load_system(path))


def judged(path: str | Path, C: object = None) -> tuple[CheckResult, object]:
    """The corrected law of a file judged by check's one pipeline, and its correction."""
    system = load_system(path)
    cm = condition_matrices(system)
    corr = correct(cm) if C is None else correct(cm, C)
    return check_corrected(system, cm, corr, CheckOptions()), corr


def one_gain_bound(cm: ConditionMatrices, beta: sp.Matrix) -> sp.Expr | float | None:
    """The exact one-gain bound of ``k alpha + beta > 0`` (classify), clipped at 0; None: infeasible."""
    ex = exact_bound(cm.alpha["k"], beta)
    if not ex.feasible or ex.bound is None:
        return None
    v = float(sp.N(ex.bound, 30)) if isinstance(ex.bound, sp.Basic) else float(ex.bound)
    return ex.bound if v > 0 else sp.S.Zero


def f(Mx: sp.Matrix) -> np.ndarray:
    return np.array(Mx.evalf(30).tolist(), dtype=float)


def a_cl(M, Md, G, D, H, Kv, C=None) -> np.ndarray:
    """The (corrected) linearization written out here, not through closed_loop."""
    M, Md, G, D, H, Kv = (np.asarray(x, dtype=float) for x in (M, Md, G, D, H, Kv))
    n = M.shape[0]
    Minv, Mdinv = np.linalg.inv(M), np.linalg.inv(Md)
    K = Md @ Minv @ H + D + (0 if C is None else G @ np.asarray(C, dtype=float))
    return np.block([[np.zeros((n, n)), Minv], [-K, -G @ Kv @ G.T @ Mdinv]])


# ----------------------------------------------------------------------------- the Pendubot, by hand


def pendubot_by_hand(g: sp.Expr) -> dict[str, object]:
    """The paper's numeric Pendubot at q_d = 0, derived without the package.

    c1 = 4, c2 = 1, c3 = 3/2, c5 = 2: M(0) = [[c1 + c2 + 2 c3, c2 + c3], [c2 + c3, c2]].
    M_d^-1(0) = [[a1, b1], [b1, X0]] = [[1, -5], [-5, 27]].  G = e1, G_perp = [0, 1],
    V = c4 g cos q1 + c5 g cos(q1 + q2): Jg = d(dV/dq2)/dq at 0 = [-c5 g, -c5 g].
    """
    M = sp.Matrix([[8, R(5, 2)], [R(5, 2), 1]])
    Mdinv = sp.Matrix([[1, -5], [-5, 27]])
    G = sp.Matrix([[1], [0]])
    D = sp.Matrix([[0, 0], [-2 * g, -2 * g]])  # G_perp^T (G_perp G_perp^T)^-1 Jg
    c1, c2, lam = sp.symbols("c1 c2 lam")
    JC = M * Mdinv * (D + G * sp.Matrix([[c1, c2]]))
    eq = sp.expand(JC[0, 1] - JC[1, 0])  # the one condition: J_C symmetric
    # min c1^2 + c2^2 subject to eq = 0 (Lagrange): 2 c = lam grad(eq), eq = 0.
    sol = sp.solve(
        [2 * c1 - lam * sp.diff(eq, c1), 2 * c2 - lam * sp.diff(eq, c2), eq], [c1, c2, lam], dict=True
    )[0]
    C = sp.Matrix([[sol[c1], sol[c2]]])
    betaC = JC.subs(sol)
    J = M * Mdinv * D
    return {"M": M, "Md": Mdinv.inv(), "G": G, "D": D, "J": J, "C": C, "betaC": betaC, "eq": eq, "c": (c1, c2)}


def test_pendubot_hand_derivation_matches_paper_beta():
    hand = pendubot_by_hand(sp.Integer(10))
    J = hand["J"]
    assert isinstance(J, sp.Matrix)
    # The paper's printed beta = sym(J): the hand matrices are the paper's design.
    assert (J + J.T) / 2 == sp.Matrix([[-550, -420], [-420, -290]])


def test_pendubot_min_norm_correction_exact():
    hand = pendubot_by_hand(sp.Integer(10))
    corr = min_norm_correction(cm_of(ROOT / "systems" / "pendubot.yaml"))
    assert corr.status is CorrectionStatus.EXACT and corr.exists
    assert corr.source is CorrectionSource.MIN_NORM
    assert corr.exact
    assert corr.C == hand["C"] == sp.Matrix([[R(1300, 53), R(-2340, 53)]])
    assert corr.C_text() == [["1300/53", "-2340/53"]]
    beta_C = sp.Matrix([[R(-35000, 53), R(-18620, 53)], [R(-18620, 53), R(-9520, 53)]])
    assert hand["betaC"] == beta_C
    assert corr.beta == beta_C and corr.J == beta_C  # J_C is symmetric, so beta_C = J_C
    assert corr.skew_residual == 0.0 and corr.asymmetry == 0.0


def test_brief_figure_for_C_belongs_to_g_981_over_100():
    # The C = [12753/530, -114777/2650] is the hand solution with g = 9.81,
    # i.e. 0.981 times the g = 10 one; with the file's g = 10 (which reproduces the
    # paper's beta) it leaves J_C non-symmetric.
    hand = pendubot_by_hand(R(981, 100))
    brief_C = sp.Matrix([[R(12753, 530), R(-114777, 2650)]])
    assert hand["C"] == brief_C
    hand10 = pendubot_by_hand(sp.Integer(10))
    c1, c2 = hand10["c"]  # type: ignore[misc]
    eq = hand10["eq"]
    assert isinstance(eq, sp.Expr)
    residual_eq = eq.subs({c1: brief_C[0], c2: brief_C[1]})
    assert residual_eq == R(-247, 50)
    v = validate_correction(cm_of(ROOT / "systems" / "pendubot.yaml"), brief_C)
    assert v.status is CorrectionStatus.NOT_SYMMETRIC and not v.exists
    assert v.source is CorrectionSource.GIVEN
    # skew(J_C) = +-eq/2 off the diagonal: Frobenius norm |eq| / sqrt(2).
    assert v.skew_residual == pytest.approx(float(abs(residual_eq)) / np.sqrt(2), rel=1e-12)
    assert v.reason is not None and "non-symmetric" in v.reason


def test_pendubot_corrected_condition_8():
    cc, _ = judged(ROOT / "systems" / "pendubot.yaml")
    # By hand: alpha = [[1, 5/9], [5/9, 25/81]] (printed), beta_C as above.
    a1, a2, a3 = 1, R(5, 9), R(25, 81)
    b1, b2, b3 = R(-35000, 53), R(-18620, 53), R(-9520, 53)
    rho = a1 * b3 + a3 * b1 - 2 * a2 * b2
    assert rho == R(560, 81)  # unchanged by the correction
    assert b1 <= 0 and b3 <= 0 and b1 * b3 - b2**2 <= 0  # case A1
    bound = max(-b1 / a1, -b3 / a3, (b2**2 - b1 * b3) / rho)  # (15) for A1
    assert bound == R(36855, 53)
    assert cc.two_by_two is not None
    assert cc.two_by_two.cases == (Case.A1,)
    assert cc.two_by_two.rho == rho
    assert cc.two_by_two.bound15 == bound
    assert cc.exact is not None and cc.exact.bound == bound
    assert cc.bounds["k"].exact == str(bound) and cc.bounds["k"].lower == float(bound)
    assert cc.feasible is True
    assert float(bound) == pytest.approx(695.377, abs=1e-3)
    assert cc.linearization is not None
    assert cc.linearization.gains == {"k": pytest.approx(2 * 36855 / 53, rel=1e-15)}


def test_pendubot_corrected_linearization_is_hurwitz_uncorrected_unstable():
    hand = pendubot_by_hand(sp.Integer(10))
    cm = cm_of(ROOT / "systems" / "pendubot.yaml")
    corr = min_norm_correction(cm)
    k = 2 * 36855 / 53
    H = k * np.array([[1, 5 / 9], [5 / 9, 25 / 81]])
    Kv = np.eye(1)
    args = (f(hand["M"]), f(hand["Md"]), f(hand["G"]), f(hand["D"]), H, Kv)  # type: ignore[arg-type]
    mre_hand = float(np.max(np.linalg.eigvals(a_cl(*args, C=f(hand["C"]))).real))  # type: ignore[arg-type]
    mre_hand_unc = float(np.max(np.linalg.eigvals(a_cl(*args)).real))
    lin = corrected_linearization(cm, corr, {"k": k}, Kv)
    assert lin.verdict is Stability.HURWITZ
    assert lin.max_real_part == pytest.approx(mre_hand, rel=1e-9)
    # Measured: -0.0979 (the issue says about -0.0998; no variant of g or C reproduces that).
    assert lin.max_real_part == pytest.approx(-0.09794, abs=1e-4)
    # The uncorrected loop at the same gain: unstable, max Re about +4.04.
    from idapbc_cli.analysis.closed_loop import assess

    A = linearize(f(cm.M), f(cm.Md), f(cm.G), f(cm.G_perp), f(cm.Jg), H, Kv)
    unc = assess(A, {"k": k}, Kv)
    assert unc.verdict is Stability.UNSTABLE
    assert unc.max_real_part == pytest.approx(mre_hand_unc, rel=1e-9)
    assert unc.max_real_part == pytest.approx(4.04, abs=0.01)


# ----------------------------------------------------------------------------- linearize(C=...)


def test_linearize_C_keyword_changes_only_the_stiffness_block():
    rng = np.random.default_rng(3)
    n, m = 3, 2
    L = rng.normal(size=(n, n))
    M = L @ L.T + n * np.eye(n)
    Md = M + np.eye(n)
    G = rng.normal(size=(n, m))
    Gp = np.cross(G[:, 0], G[:, 1])[None, :]
    Jg, H, Kv, C = rng.normal(size=(1, n)), np.eye(n), np.eye(m), rng.normal(size=(m, n))
    A0 = linearize(M, Md, G, Gp, Jg, H, Kv)
    assert np.array_equal(A0, linearize(M, Md, G, Gp, Jg, H, Kv, C=None))
    A1 = linearize(M, Md, G, Gp, Jg, H, Kv, C=C)
    expected = A0.copy()
    expected[n:, :n] -= G @ C
    assert np.allclose(A1, expected, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------- every benchmark design


@pytest.mark.parametrize("path", SYSTEMS, ids=lambda p: Path(p).stem)
def test_benchmark_corrected_design_passes(path: str):
    system = load_system(path)
    cm = condition_matrices(system)
    alphas = [cm.alpha[g] for g in cm.gains]
    fin0 = finsler(alphas, cm.beta)
    if not fin0.feasible:
        pytest.skip("the design does not pass Finsler's test")
    corr = min_norm_correction(cm)
    assert corr.exists
    # Independent: J_C = M Md^-1 (D + G C), written out here, is symmetric.
    JC = f(cm.M) @ np.linalg.inv(f(cm.Md)) @ (f(cm.D) + f(cm.G) @ corr.C_float())
    assert np.allclose(JC, JC.T, rtol=0, atol=1e-9 * max(1.0, np.abs(JC).max()))
    cc = check_corrected(system, cm, corr, CheckOptions())
    assert cc.feasible is True
    # A full set of invariants: Finsler's restricted eigenvalues (and rho) do not move.
    assert cc.finsler is not None
    assert cc.finsler.restricted_eigenvalues == pytest.approx(fin0.restricted_eigenvalues, rel=1e-9, abs=1e-12)
    assert cc.linearization is not None
    probe = cc.linearization.gains
    # The probe satisfies the corrected (8): sum k_i alpha_i + beta_C > 0 (numpy).
    Ck = f(corr.beta) + sum(probe[g] * f(cm.alpha[g]) for g in cm.gains)
    assert np.linalg.eigvalsh(Ck)[0] > 0
    Kv = np.eye(system.m) if system.Kv is None else f(sp.Matrix(system.ground(system.Kv)))
    lin = corrected_linearization(cm, corr, probe, Kv)
    H = sum(probe[g] * f(cm.alpha[g]) for g in cm.gains)
    mre = float(np.max(np.linalg.eigvals(a_cl(f(cm.M), f(cm.Md), f(cm.G), f(cm.D), H, Kv, C=corr.C_float())).real))
    if Path(path).stem == "cable_robot":
        # eta is already exact there: C = 0, and the undamped out-of-plane swing stays marginal.
        assert corr.C == sp.zeros(2, 3)
        assert lin.verdict is Stability.MARGINAL
    else:
        assert lin.verdict is Stability.HURWITZ
        assert mre < 0
    if len(cm.gains) == 1:
        # The corrected one-gain bound is sharp: just above it (8) holds, just below it fails.
        lo = float(cc.bounds[cm.gains[0]].lower)  # type: ignore[arg-type]
        a = f(cm.alpha[cm.gains[0]])
        assert np.linalg.eigvalsh(f(corr.beta) + lo * (1 + 1e-6) * a)[0] > 0
        if lo > 0:
            assert np.linalg.eigvalsh(f(corr.beta) + lo * (1 - 1e-6) * a)[0] < 0
        if cc.two_by_two is not None:
            # rho is unchanged: the hand formula on the original beta.
            al, b = cm.alpha[cm.gains[0]], cm.beta
            rho0 = al[0, 0] * b[1, 1] + al[1, 1] * b[0, 0] - 2 * al[0, 1] * b[0, 1]
            assert sp.simplify(cc.two_by_two.rho - rho0) == 0


@pytest.mark.parametrize(
    "path", [ROOT / "systems" / "cable_robot.yaml", ROOT / "tests" / "data" / "coupled_stable.yaml"], ids=lambda p: p.stem
)
def test_symmetric_J_gets_zero_correction(path: Path):
    cm = cm_of(path)
    assert all(e == 0 for e in cm.skew)  # the premise
    corr = min_norm_correction(cm)
    n, m = cm.G.shape
    assert corr.exists and corr.exact
    assert corr.C == sp.zeros(m, n)
    assert corr.beta == cm.beta
    # The corrected linearization is the uncorrected one.
    H = sum(f(a) for a in cm.alpha.values())
    A0 = linearize(f(cm.M), f(cm.Md), f(cm.G), f(cm.G_perp), f(cm.Jg), H, np.eye(m))
    A1 = linearize(f(cm.M), f(cm.Md), f(cm.G), f(cm.G_perp), f(cm.Jg), H, np.eye(m), C=corr.C_float())
    assert np.array_equal(A0, A1)


# ----------------------------------------------------------------------------- exact vs batched float


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


@pytest.mark.parametrize("path", [*SYSTEMS, str(FIXTURE_4DOF)], ids=lambda p: Path(p).stem)
def test_batched_route_agrees_with_exact_route(path: str):
    cm = cm_of(path)
    corr = min_norm_correction(cm, with_target=False)
    N = 3  # the same design three times: the batch must not mix rows
    stack = [np.repeat(f(x)[None], N, axis=0) for x in (cm.M, cm.Md, cm.G, cm.G_perp, cm.Jg)]
    b = batched_correction(*stack)
    for i in range(N):
        assert _rel(b.C[i], corr.C_float()) <= 1e-9 or np.abs(corr.C_float()).max() == 0 == np.abs(b.C[i]).max()
        assert _rel(b.beta[i], f(corr.beta)) <= 1e-9
        assert bool(b.exists[i]) is corr.exists
        assert b.asymmetry[i] == pytest.approx(corr.asymmetry, rel=1e-9, abs=1e-12)


def test_inexact_inputs_take_the_float_route_and_agree():
    cm = cm_of(ROOT / "systems" / "pendubot.yaml")
    fl = dataclasses.replace(
        cm,
        **{k: getattr(cm, k).applyfunc(lambda e: sp.Float(e, 30)) for k in ("M", "Md", "Md_inv", "G", "G_perp", "Jg", "D", "J")},
    )
    c_float = min_norm_correction(fl)
    c_exact = min_norm_correction(cm)
    assert not c_float.exact and c_float.exists and c_float.C_text() is None
    assert _rel(c_float.C_float(), c_exact.C_float()) <= 1e-9
    assert _rel(f(c_float.beta), f(c_exact.beta)) <= 1e-9


# ----------------------------------------------------------------------------- n = 4, m = 2: no C exists


def test_4dof_fixture_is_a_valid_design():
    from idapbc_cli.analysis.model_checks import CheckStatus, run_checks

    checks = run_checks(load_system(FIXTURE_4DOF))
    assert [c.id for c in checks if c.status is CheckStatus.FAIL] == []
    assert {c.id for c in checks} >= {"M_pd", "Md_pd", "equilibrium", "pde"}


def test_4dof_fixture_has_no_correction_and_a_target_inertia():
    cm = cm_of(FIXTURE_4DOF)
    # Hand (see the YAML comments): X = 3 B - 2 I = [[1, -3], [3, 1]].
    assert existence_matrix(cm) == sp.Matrix([[1, -3], [3, 1]])
    assert finsler([cm.alpha[g] for g in cm.gains], cm.beta).feasible is True  # sym(X) = I > 0
    corr = min_norm_correction(cm)
    assert corr.status is CorrectionStatus.NONE_EXISTS and not corr.exists
    assert corr.asymmetry == pytest.approx(3 * np.sqrt(2), rel=1e-12)  # |[[0, -3], [3, 0]]|_F
    assert corr.skew_residual > 0
    assert corr.reason is not None and "no C makes J_C symmetric" in corr.reason
    t = corr.target
    assert t is not None and t.found, t
    Md = np.array(t.Md)
    # Independent verification of the stated conditions.
    Jg, M, Gp = f(cm.Jg), f(cm.M), f(cm.G_perp)
    X = Jg @ np.linalg.inv(M) @ Md @ Gp.T
    assert np.allclose(Md, Md.T, rtol=0, atol=1e-12)
    assert np.linalg.eigvalsh(Md)[0] > 0
    assert np.linalg.norm(X - X.T) <= 1e-9 * np.linalg.norm(X)
    assert np.linalg.eigvalsh((X + X.T) / 2)[0] > 0
    # Hand optimum: B -> sym(B) = I, i.e. M_d = [[4 I, I], [I, 2 I]], distance 2.
    I2 = np.eye(2)
    assert np.allclose(Md, np.block([[4 * I2, I2], [I2, 2 * I2]]), rtol=0, atol=1e-4)
    assert t.distance == pytest.approx(2.0, rel=1e-6)
    # At the target a correction exists (the float route).
    Mdinv = np.linalg.inv(Md)
    J_t = M @ Mdinv @ f(cm.D)
    cm_t = dataclasses.replace(
        cm,
        Md=sp.Matrix(Md.tolist()),
        Md_inv=sp.Matrix(Mdinv.tolist()),
        J=sp.Matrix(J_t.tolist()),
        beta=sp.Matrix(((J_t + J_t.T) / 2).tolist()),
        skew=sp.Matrix(((J_t - J_t.T) / 2).tolist()),
    )
    corr_t = min_norm_correction(cm_t)
    assert corr_t.exists, corr_t.reason
    b = batched_correction(M[None], Md[None], f(cm.G)[None], Gp[None], Jg[None])
    assert bool(b.exists[0])
    assert json.dumps(corr.as_dict(), allow_nan=False)


def test_4dof_target_infeasible_when_unmatched_field_cannot_grow():
    cm = cm_of(FIXTURE_4DOF)
    # By hand: with Jg = [0 | -I] (no spring coupling, pendulums hanging down),
    # X = Jg M^-1 M_d G_perp^T = -E, minus the lower-right block of M_d, which is
    # negative definite for every M_d > 0: no target exists.
    Jg = sp.Matrix([[0, 0, -1, 0], [0, 0, 0, -1]])
    D = cm.G_perp.T * (cm.G_perp * cm.G_perp.T).inv() * Jg
    J = cm.M * cm.Md_inv * D
    bad = dataclasses.replace(cm, Jg=Jg, D=D, J=J, beta=(J + J.T) / 2, skew=(J - J.T) / 2)
    t = target_inertia(bad)
    assert not t.found and t.Md is None
    assert "no M_d(q_d)" in t.reason


def test_validate_correction_cases():
    cm = cm_of(ROOT / "systems" / "pendubot.yaml")
    base = min_norm_correction(cm)
    # Another valid C: add lam G^T M_d^-1 M (then P C adds lam P P^T, symmetric).
    P = cm.M * cm.Md_inv * cm.G
    lam = R(1, 7)
    v = validate_correction(cm, base.C + lam * P.T)
    assert v.status is CorrectionStatus.EXACT and v.exact
    assert v.beta == base.beta + lam * P * P.T
    # A float C is judged in floats.
    vf = validate_correction(cm, base.C_float())
    assert vf.exists and not vf.exact
    with pytest.raises(UsageError, match="1 x 2"):
        validate_correction(cm, sp.Matrix([[1, 2, 3]]))
    # n = 4 fixture: a given C cannot help.
    cm4 = cm_of(FIXTURE_4DOF)
    v4 = validate_correction(cm4, sp.zeros(2, 4))
    assert v4.status is CorrectionStatus.NONE_EXISTS
    assert v4.target is None  # only on request


def test_free_parameters_are_a_usage_error():
    cm = condition_matrices(load_system(ROOT / "systems" / "pendubot.yaml", {"X0": "null"}))
    with pytest.raises(UsageError, match="X0"):
        min_norm_correction(cm)


# ----------------------------------------------------------------------------- random designs, n - m = 1


@st.composite
def designs(draw: st.DrawFn) -> tuple[ConditionMatrices, np.ndarray, float]:
    n = draw(st.integers(2, 4))
    m = n - 1
    ints = st.integers(-2, 2)

    def mat(r: int, c: int) -> sp.Matrix:
        return sp.Matrix(r, c, [draw(ints) for _ in range(r * c)])

    L, Ld = mat(n, n), mat(n, n)
    M = L * L.T + sp.eye(n)
    Md = Ld * Ld.T + sp.eye(n)
    G = mat(n, m)
    if G.rank() < m:
        G = G + sp.eye(n)[:, :m] * 3
    if G.rank() < m:
        G = sp.eye(n)[:, :m]
    Gp = G.T.nullspace()[0].T
    Gp = Gp * sp.lcm([sp.fraction(e)[1] for e in Gp])
    Jg = mat(1, n)
    X = (Jg * M.inv() * Md * Gp.T)[0, 0]
    if X == 0:
        Jg = Gp * Md.inv() * M  # X = Gp Gp^T > 0
        X = (Jg * M.inv() * Md * Gp.T)[0, 0]
    if X < 0:
        Jg = -Jg  # the unmatched gravity must grow where V_dh cannot act
    Mdinv = Md.inv()
    D = Gp.T * (Gp * Gp.T).inv() * Jg
    J = M * Mdinv * D
    # A full set of invariants, one shared gain: grad z_i = columns of M M_d^-1 G.
    grads = [(M * Mdinv * G)[:, i] for i in range(m)]
    alpha = sum((g * g.T for g in grads), sp.zeros(n, n))
    cm = ConditionMatrices(
        gains=("k",), alpha={"k": alpha}, grad_z=tuple(grads), beta=(J + J.T) / 2, skew=(J - J.T) / 2,
        J=J, Jg=Jg, D=D, M=M, Md=Md, Md_inv=Mdinv, G=G, G_perp=Gp,
    )
    Kv = np.diag([draw(st.sampled_from([0.5, 1.0, 3.0])) for _ in range(m)])
    factor = draw(st.sampled_from([1.05, 1.5, 3.0, 30.0]))
    return cm, Kv, factor


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(designs())
def test_random_corrected_designs_are_never_unstable(design: tuple[ConditionMatrices, np.ndarray, float]):
    cm, Kv, factor = design
    assert finsler([cm.alpha["k"]], cm.beta).feasible  # by construction
    corr = min_norm_correction(cm)
    assert corr.exists and corr.exact  # n - m = 1: always
    JC = f(cm.M) @ np.linalg.inv(f(cm.Md)) @ (f(cm.D) + f(cm.G) @ corr.C_float())
    assert np.allclose(JC, JC.T, rtol=0, atol=1e-9 * max(1.0, np.abs(JC).max()))
    b = batched_correction(*(f(x)[None] for x in (cm.M, cm.Md, cm.G, cm.G_perp, cm.Jg)))
    assert _rel(b.C[0], corr.C_float()) <= 1e-9 or np.abs(corr.C_float()).max() == 0
    assert _rel(b.beta[0], f(corr.beta)) <= 1e-9
    lo = one_gain_bound(cm, corr.beta)
    assert lo is not None
    lo_f = float(sp.N(lo, 30)) if isinstance(lo, sp.Basic) else float(lo)
    k = factor * lo_f if lo_f > 0 else factor
    assert np.linalg.eigvalsh(f(corr.beta) + k * f(cm.alpha["k"]))[0] > 0
    lin = corrected_linearization(cm, corr, {"k": k}, Kv)
    assert lin.verdict is not Stability.UNSTABLE


def test_correct_dispatches_and_bounds_have_check_form():
    cm = cm_of(ROOT / "systems" / "pendubot.yaml")
    assert correct(cm).C == min_norm_correction(cm).C
    given_C = sp.Matrix([[1, 2]])
    assert correct(cm, given_C).source is CorrectionSource.GIVEN
    cc, _ = judged(ROOT / "systems" / "pendubot.yaml")
    assert {g: b.as_dict() for g, b in cc.bounds.items()} == {
        "k": {"lower": 36855 / 53, "upper": None, "strict": True, "exact": "36855/53"}
    }
    vt, _ = judged(ROOT / "systems" / "vtol.yaml")
    b = {g: x.as_dict() for g, x in vt.bounds.items()}
    assert b["k2"]["exact"] == "0" and b["k2"]["lower"] == 0.0
    assert json.dumps(b, allow_nan=False)


def _random_rational_cm(seed: int, n: int, m: int) -> ConditionMatrices:
    """A random design with small integer data (invariants are not needed here)."""
    rng = np.random.default_rng(seed)

    def mat(r: int, c: int) -> sp.Matrix:
        return sp.Matrix(rng.integers(-3, 4, size=(r, c)).tolist())

    L, Ld = mat(n, n), mat(n, n)
    M, Md = L * L.T + sp.eye(n), Ld * Ld.T + sp.eye(n)
    G = mat(n, m) + sp.eye(n)[:, :m] * 5  # diagonally dominant columns: rank m
    Gp = sp.Matrix.hstack(*G.T.nullspace()).T
    Jg = mat(n - m, n)
    Mdinv = Md.inv()
    D = Gp.T * (Gp * Gp.T).inv() * Jg
    J = M * Mdinv * D
    return ConditionMatrices(
        gains=(), alpha={}, grad_z=(), beta=(J + J.T) / 2, skew=(J - J.T) / 2,
        J=J, Jg=Jg, D=D, M=M, Md=Md, Md_inv=Mdinv, G=G, G_perp=Gp,
    )


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize(("n", "m"), [(2, 1), (3, 2), (4, 3), (3, 1), (4, 2)])
def test_batched_agrees_with_exact_on_random_designs(seed: int, n: int, m: int):
    cm = _random_rational_cm(seed, n, m)
    corr = min_norm_correction(cm, with_target=False)
    b = batched_correction(*(f(x)[None] for x in (cm.M, cm.Md, cm.G, cm.G_perp, cm.Jg)))
    assert _rel(b.C[0], corr.C_float()) <= 1e-9
    assert _rel(b.J[0], f(corr.J)) <= 1e-9
    assert bool(b.exists[0]) is corr.exists
    # Existence is exactly the symmetry of X = Jg M^-1 M_d G_perp^T (computed here).
    X = cm.Jg * cm.M.inv() * cm.Md * cm.G_perp.T
    assert corr.exists is (X == X.T)
    if n - m == 1:
        assert corr.exists
    # Minimum norm: C is Frobenius-orthogonal to the kernel of C -> skew(P C), which is
    # {S P^T : S symmetric m x m} (P C symmetric with P of full column rank), i.e.
    # tr(S P^T C^T) = 0 for every symmetric S: sym(C P) = 0.
    P = cm.M * cm.Md_inv * cm.G
    CP = corr.C * P
    assert (CP + CP.T).applyfunc(sp.expand) == sp.zeros(m, m)


def test_zero_bound_is_not_rounding_noise_for_rank_two_alpha():
    # Found by the property test: alpha has rank 2 (two invariants, one gain), so the
    # bound comes from classify's float route, which returned 2.35e-14 for a true 0.
    # beta = J is symmetric of rank one with positive trace, so beta >= 0, and Finsler's
    # test holds (beta > 0 on null(alpha)): then every k > 0 satisfies (8), the bound is 0.
    M = sp.Matrix([[4, -1, 0], [-1, 4, 2], [0, 2, 3]])
    Md = sp.Matrix([[2, 2, -1], [2, 9, -6], [-1, -6, 6]])
    G = sp.Matrix([[0, 1], [1, -2], [0, -1]])
    Gp = sp.Matrix([[1, 0, 1]])
    Jg = sp.Matrix([[56, 23, 41]]) / 27
    Mdinv = Md.inv()
    D = Gp.T * (Gp * Gp.T).inv() * Jg
    J = M * Mdinv * D
    grads = [(M * Mdinv * G)[:, i] for i in range(2)]
    alpha = sum((g * g.T for g in grads), sp.zeros(3, 3))
    cm = ConditionMatrices(
        gains=("k",), alpha={"k": alpha}, grad_z=tuple(grads), beta=(J + J.T) / 2, skew=(J - J.T) / 2,
        J=J, Jg=Jg, D=D, M=M, Md=Md, Md_inv=Mdinv, G=G, G_perp=Gp,
    )
    beta = (J + J.T) / 2
    assert beta.rank() == 1 and beta.trace() > 0  # so beta >= 0
    assert (J - J.T) == sp.zeros(3, 3)
    corr = min_norm_correction(cm)
    assert one_gain_bound(cm, corr.beta) == 0  # the probe is then k = 1 (docs/method.md, "Verdict")


# ----------------------------------------------------------------------------- the nonlinear corrected law


def pendubot_corrected_loop(x: np.ndarray, k: float, C: np.ndarray | None, kv: float = 1.0) -> np.ndarray:
    """Plant (1) under u_C = u - C (q - q_d), u the law (3), written out here.

    The Pendubot of the paper (c1 = 4, c2 = 1, c3 = 3/2, c5 = 2, g = 10, a1 = 1,
    b1 = -5, X0 = 27) with M_d held at its q_d value and J2 = 0: neither enters
    the linearization at (q_d, 0), and q_d = 0 stays an equilibrium.
    """
    q, p = x[:2], x[2:]
    c3, c5, g, c4 = 1.5, 2.0, 10.0, 5.0
    cq = np.cos(q[1])
    M = np.array([[5 + 2 * c3 * cq, 1 + c3 * cq], [1 + c3 * cq, 1.0]])
    Minv = np.linalg.inv(M)
    Mdinv = np.array([[1.0, -5.0], [-5.0, 27.0]])
    Md = np.linalg.inv(Mdinv)
    s = np.sin(q[1])
    dM = np.array([[-2 * c3 * s, -c3 * s], [-c3 * s, 0.0]])
    v = Minv @ p
    grad_H = np.array(
        [-c4 * g * np.sin(q[0]) - c5 * g * np.sin(q[0] + q[1]), -0.5 * v @ dM @ v - c5 * g * np.sin(q[0] + q[1])]
    )
    # z = q1 + 8/9 log(sec q2 + tan q2) - q2/3 (the file's invariant with delta1/delta4 = -8/9).
    z = q[0] + 8 / 9 * np.log(1 / np.cos(q[1]) + np.tan(q[1])) - q[1] / 3
    grad_Hd = k * z * np.array([1.0, 8 / 9 / np.cos(q[1]) - 1 / 3])
    G = np.array([[1.0], [0.0]])
    u = np.linalg.solve(G.T @ G, G.T @ (grad_H - Md @ Minv @ grad_Hd)) - kv * G.T @ Mdinv @ p
    if C is not None:
        u = u - C @ q
    return np.concatenate([Minv @ p, -grad_H + G @ u])


def test_corrected_linearization_matches_finite_difference_jacobian():
    cm = cm_of(ROOT / "systems" / "pendubot.yaml")
    corr = min_norm_correction(cm)
    C = corr.C_float()
    k = 2 * 36855 / 53
    x0 = np.zeros(4)
    assert np.all(pendubot_corrected_loop(x0, k, C) == 0.0)
    h = 1e-6
    cols = []
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        cols.append((pendubot_corrected_loop(x0 + e, k, C) - pendubot_corrected_loop(x0 - e, k, C)) / (2 * h))
    A_fd = np.column_stack(cols)
    H = k * f(cm.alpha["k"])
    A = linearize(f(cm.M), f(cm.Md), f(cm.G), f(cm.G_perp), f(cm.Jg), H, np.eye(1), C=C)
    assert np.linalg.norm(A_fd - A) <= 1e-8 * np.linalg.norm(A)


def test_corrected_pendubot_converges_and_uncorrected_diverges():
    from scipy.integrate import solve_ivp

    cm = cm_of(ROOT / "systems" / "pendubot.yaml")
    corr = min_norm_correction(cm)
    k = 2 * 36855 / 53
    lin = corrected_linearization(cm, corr, {"k": k})
    tau = 1 / -lin.max_real_part  # slowest time constant, about 10.2 s
    x0 = np.array([0.02, 0.02, 0.0, 0.0])
    horizon = 10 * tau
    sol = solve_ivp(
        lambda t, x: pendubot_corrected_loop(x, k, corr.C_float()), (0, horizon), x0,
        method="LSODA", rtol=1e-8, atol=1e-11,
    )
    assert sol.success
    # The slowest mode decays by e^-10 = 4.5e-5 over the horizon; the modes are far
    # from orthogonal, so allow a factor of about 200 (measured: 2.2e-3 of the start).
    assert np.linalg.norm(sol.y[:, -1]) <= 1e-2 * np.linalg.norm(x0)
    # Without the correction the same start leaves the neighbourhood (max Re = +4.04).
    def away(t: float, x: np.ndarray) -> float:
        return float(np.linalg.norm(x[:2]) - 0.5)

    away.terminal = True  # type: ignore[attr-defined]
    bad = solve_ivp(
        lambda t, x: pendubot_corrected_loop(x, k, None), (0, horizon), x0, method="LSODA",
        rtol=1e-8, atol=1e-11, events=away,
    )
    assert bad.t_events[0].size == 1 and bad.t_events[0][0] < 5.0


def test_batched_route_survives_a_degenerate_point():
    cm = cm_of(ROOT / "systems" / "pendubot.yaml")
    stack = [np.repeat(f(x)[None], 2, axis=0) for x in (cm.M, cm.Md, cm.G, cm.G_perp, cm.Jg)]
    stack[2][1] = 0.0  # G = 0 at the second point: nothing can be corrected there
    b = batched_correction(*stack)
    assert _rel(b.C[0], min_norm_correction(cm).C_float()) <= 1e-9
    assert np.all(b.C[1] == 0) and not bool(b.exists[1])
