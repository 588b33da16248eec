"""Cases (14), rho and bound (15), the exact bound and Finsler's test.

Expected figures are derived by hand in each test's comment, or by an
independent method (bisection on the smallest eigenvalue).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from idapbc_cli.analysis.classify import Case, classify_2x2, classify_raw, exact_bound, finsler

R = sp.Rational


def M(rows: list[list[object]]) -> sp.Matrix:
    return sp.Matrix([[sp.nsimplify(x) for x in r] for r in rows])


def test_paper_pendubot_numbers() -> None:
    # Section IV.C: rho = a1 b3 + a3 b1 - 2 a2 b2 = -290 - 550*25/81 + 2*(5/9)*420 = 560/81.
    a = M([[1, R(5, 9)], [R(5, 9), R(25, 81)]])
    b = M([[-550, -420], [-420, -290]])
    t = classify_2x2(a, b)
    assert t.cases == (Case.A1,)
    assert t.rho == R(560, 81)
    assert f"{float(t.rho):.2f}" == "6.91"  # as printed in the paper
    # (15): max(550, 290*81/25, (420^2 - 550*290)/rho) = 16900*81/560
    assert t.bound15 == R(16900 * 81, 560)
    assert f"{float(t.bound15):.2f}" == "2444.46"
    assert exact_bound(a, b).bound == t.bound15


def test_boundary_beta3_zero_gives_A1_and_A3() -> None:
    # a = (1, 1); beta3 = 0, beta1 = -1 <= 0, det = -1 <= 0 -> A1; beta1*beta3 = 0 -> A3.
    # rho = 0 + (-1) - 2*(-1) = 1; terms: -b1/a1 = 1, -b3/a3 = 0, (1 - 0)/1 = 1 -> k > 1.
    t = classify_2x2(M([[1, 1], [1, 1]]), M([[-1, -1], [-1, 0]]))
    assert t.cases == (Case.A1, Case.A3)
    assert t.rho == 1 and t.bound15 == 1


def test_boundary_beta1_zero() -> None:
    # Mirror of the previous case: beta1 = 0, beta3 = -1.
    t = classify_2x2(M([[1, 1], [1, 1]]), M([[0, -1], [-1, -1]]))
    assert t.cases == (Case.A1, Case.A3)
    assert t.bound15 == 1


def test_boundary_rho_zero_is_infeasible() -> None:
    # alpha = e1 e1^T, beta = diag(1, 0): e2 is unshaped and beta_22 = 0 -> rho = 0, no gain.
    a, b = M([[1, 0], [0, 0]]), M([[1, 0], [0, 0]])
    t = classify_2x2(a, b)
    assert t.rho == 0
    assert t.bound15 is None
    assert set(t.cases) == {Case.A2, Case.A3}
    assert exact_bound(a, b).feasible is False
    assert finsler([a], b).feasible is False


def test_beta_positive_definite_any_gain() -> None:
    t = classify_2x2(M([[1, 1], [1, 1]]), M([[2, 0], [0, 3]]))
    assert t.cases == (Case.PD,)
    assert t.bound15 == 0
    assert float(exact_bound(M([[1, 1], [1, 1]]), M([[2, 0], [0, 3]])).bound) < 0  # type: ignore[arg-type]


def test_beta_negative_definite_no_gain() -> None:
    a, b = M([[1, 1], [1, 1]]), M([[-1, 0], [0, -2]])
    t = classify_2x2(a, b)
    assert t.cases == (Case.ND,) and t.case is not None and t.case.value == "infeasible"
    assert t.bound15 is None
    assert exact_bound(a, b).feasible is False


def test_alpha1_zero_drops_term() -> None:
    # a = (0, 2): alpha = diag(0, 4). beta = [[1, 1], [1, -5]]: A3 only.
    # k alpha + beta = [[1, 1], [1, 4k - 5]], det = 4k - 6 > 0 iff k > 3/2;
    # (15) without the -b1/a1 term: max(5/4, (1 + 5)/4) = 3/2.
    a, b = M([[0, 0], [0, 4]]), M([[1, 1], [1, -5]])
    t = classify_2x2(a, b)
    assert t.cases == (Case.A3,)
    assert t.bound15 == R(3, 2)
    assert [lbl for lbl, _ in t.terms] == ["-beta3/alpha3", "(beta2^2 - beta1 beta3)/rho"]
    assert exact_bound(a, b).bound == R(3, 2)


def test_case_A2() -> None:
    # a = (1, -1), beta = [[1, 2], [2, 1]]: rho = 1 + 1 + 4 = 6, bound (4 - 1)/6 = 1/2.
    t = classify_2x2(M([[1, -1], [-1, 1]]), M([[1, 2], [2, 1]]))
    assert t.cases == (Case.A2,)
    assert t.rho == 6 and t.bound15 == R(1, 2)


def test_irrational_entries_use_tolerance() -> None:
    # beta3 = sqrt(2) - sqrt(2) written so that sympy keeps it exact zero -> same as b3 = 0.
    s2 = sp.sqrt(2)
    t = classify_2x2(M([[1, 1], [1, 1]]), sp.Matrix([[-s2, -s2], [-s2, s2 - s2]]))
    assert Case.A1 in t.cases and Case.A3 in t.cases


def test_exact_bound_three_by_three_against_hand() -> None:
    # alpha = e1 e1^T, beta = [[-4, 1, 0], [1, 1, 0], [0, 0, 2]]: B_NN = diag(1, 2) > 0,
    # S0 = -4 - 1*1*1 = -5, so k > 5.
    a = M([[1, 0, 0], [0, 0, 0], [0, 0, 0]])
    b = M([[-4, 1, 0], [1, 1, 0], [0, 0, 2]])
    assert exact_bound(a, b).bound == 5
    # The float path (irrational scaling) gives the same.
    fb = exact_bound(a * sp.sqrt(2), b)
    assert float(fb.bound) == pytest.approx(5 / np.sqrt(2), rel=1e-12)  # type: ignore[arg-type]


def test_finsler_multi_gain() -> None:
    # Cable-robot shape: alpha1 = e1e1^T, alpha2 = e2e2^T, beta = diag(0, 0, c).
    a1, a2 = M([[1, 0, 0], [0, 0, 0], [0, 0, 0]]), M([[0, 0, 0], [0, 1, 0], [0, 0, 0]])
    assert finsler([a1, a2], M([[0, 0, 0], [0, 0, 0], [0, 0, 3]])).feasible is True
    res = finsler([a1, a2], M([[0, 0, 0], [0, 0, 0], [0, 0, -3]]))
    assert res.feasible is False and "where no gain acts" in res.detail
    assert res.restricted_eigenvalues == pytest.approx((-3.0,))


def test_symbolic_signs_undecided() -> None:
    c = sp.Symbol("c", real=True)
    t = classify_2x2(M([[1, 1], [1, 1]]), sp.Matrix([[c, 0], [0, -1]]))
    assert not t.decided and t.cases == ()


def test_classify_raw_rejects_bad_matrices() -> None:
    from idapbc_cli.base.errors import IdapbcError

    with pytest.raises(IdapbcError, match="rank one"):
        classify_raw("[[1, 0], [0, 1]]", "[[1, 0], [0, 1]]")
    with pytest.raises(IdapbcError, match="not symmetric"):
        classify_raw("[[1, 1], [1, 1]]", "[[1, 2], [0, 1]]")
    with pytest.raises(IdapbcError, match="positive semidefinite"):
        classify_raw("[[-1, 1], [1, -1]]", "[[1, 0], [0, 1]]")


def _bisect_bound(a: np.ndarray, b: np.ndarray, hi: float = 1e4) -> float | None:
    """Independent: inf{k >= 0 : min eig(k a + b) > 0} by bisection."""
    def ok(k: float) -> bool:
        C = k * a + b
        ev = np.linalg.eigvalsh(C)
        return bool(ev[0] > 1e-12 * max(1.0, float(np.max(np.abs(ev)))))

    if not ok(hi):
        return None
    if ok(0.0):
        return 0.0
    lo = 0.0
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


small = st.integers(min_value=-9, max_value=9)


@settings(max_examples=150, deadline=None)
@given(small, small, small, small, small)
def test_formula_15_equals_exact_bound_and_bisection(u1: int, u2: int, b1: int, b2: int, b3: int) -> None:
    if u1 == 0 and u2 == 0:
        return
    a = sp.Matrix([[u1 * u1, u1 * u2], [u1 * u2, u2 * u2]])
    b = sp.Matrix([[b1, b2], [b2, b3]])
    t = classify_2x2(a, b)
    ex = exact_bound(a, b)
    ref = _bisect_bound(np.array(a.tolist(), float), np.array(b.tolist(), float))
    if t.bound15 is None:
        assert ex.feasible is False
        assert ref is None
        return
    k15 = max(Fraction(str(t.bound15)), Fraction(0))
    kx = max(Fraction(str(ex.bound)), Fraction(0))
    assert k15 == kx
    assert ref is not None and ref == pytest.approx(float(k15), rel=1e-6, abs=1e-6)
