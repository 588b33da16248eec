"""Cases A1/A2/A3, rho, the bound (15), the exact one-gain bound and Finsler's test.

This module owns the decisions on condition (8), ``sum_i k_i alpha_i + beta > 0``,
that need no SDP solver (docs/method.md "Feasibility before choosing gains", "Exact
bound for one gain, any n" and "Formula (15) and the cases, exactly"):

* :func:`finsler` -- some gains exist iff beta is positive definite on the
  common null space N of the alpha_i;
* :func:`classify_2x2` -- the paper's cases (14), rho and the bound (15), with
  the a1 = 0 / a3 = 0 terms dropped where the paper would divide by zero;
* :func:`exact_bound` -- inf{k : k alpha + beta > 0} for one gain in any n, by
  the null-space / Schur-complement formula.

Decisions are exact when every entry is rational, use a tolerance relative to
|beta| otherwise, and are ``None`` (undecided) when free symbols keep a sign open.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import sympy as sp

from ..base.deadline import step
from ..base.exact import REL_TOL, is_exact, positive_definite, sign_of, tidy, to_numpy


class Case(StrEnum):
    """The situations of (14), plus the two the paper leaves out."""

    A1 = "A1"
    A2 = "A2"
    A3 = "A3"
    PD = "PD"  # beta > 0: every k > 0 works
    ND = "infeasible"  # beta < 0: no k works


def _all_exact(*mats: sp.Matrix) -> bool:
    return all(is_exact(e) for m in mats for e in m)


def _scale(beta: sp.Matrix) -> float:
    vals = [abs(float(sp.N(e))) for e in beta if not e.free_symbols]
    return max(vals + [0.0]) or 1.0




@dataclass(frozen=True)
class FinslerResult:
    """Whether *some* gains satisfy (8): beta restricted to N = ∩ null(alpha_i)."""

    feasible: bool | None
    null_dim: int
    restricted_eigenvalues: tuple[float, ...]
    detail: str


def finsler(alphas: list[sp.Matrix], beta: sp.Matrix) -> FinslerResult:
    """Finsler's test: gains exist iff ``N^T beta N > 0`` on ``N = ∩ null(alpha_i)``.

    Parameters
    ----------
    alphas
        The positive semidefinite alpha matrices (one per gain).
    beta
        The symmetric part of J.

    Returns
    -------
    FinslerResult
        ``feasible`` is None when free parameters keep the sign undecided.
    """
    step("feasibility (Finsler)")
    n = beta.shape[0]
    stacked = sp.Matrix.vstack(*alphas)
    symbolic = any(e.free_symbols for e in [*stacked, *beta])
    if symbolic or _all_exact(stacked, beta):
        basis = stacked.nullspace()
        if not basis:
            return FinslerResult(True, 0, (), "the alpha_i have no common null space: large gains satisfy (8)")
        N = sp.Matrix.hstack(*basis)
        B = (N.T * beta * N).applyfunc(sp.cancel)
        pd = positive_definite(B)
        eig: tuple[float, ...] = ()
        if not symbolic:
            # Report eigenvalues in an orthonormal basis (basis-independent sign, readable size).
            Q, _ = np.linalg.qr(to_numpy(N))
            raw = np.linalg.eigvalsh(Q.T @ to_numpy(beta) @ Q)
            # Rounding residue of an exact zero prints as 0, not 4.9e-32.
            eig = tuple(0.0 if abs(x) <= REL_TOL * _scale(beta) else float(x) for x in raw)
    else:
        from .numeric import common_null_stack

        A = common_null_stack([to_numpy(a)[None] for a in alphas])[0]
        _, sv, vt = np.linalg.svd(A)
        tol = REL_TOL * max(1.0, sv[0] if sv.size else 1.0) * n
        rank = int((sv > tol).sum())
        Nn = vt[rank:].T
        if Nn.shape[1] == 0:
            return FinslerResult(True, 0, (), "the alpha_i have no common null space: large gains satisfy (8)")
        eig = tuple(float(x) for x in np.linalg.eigvalsh(Nn.T @ to_numpy(beta) @ Nn))
        pd = eig[0] > REL_TOL * _scale(beta)
        N = sp.Matrix(Nn)
    dim = N.shape[1]
    # Symbolic mode has no numeric eigenvalues to show: say nothing rather than "()".
    shown = f" (eigenvalues {', '.join(f'{x:.6g}' for x in eig)})" if eig else ""
    if pd is None:
        return FinslerResult(None, dim, eig, f"beta on the {dim}-dimensional null space of the alpha_i depends on free parameters")
    if pd:
        return FinslerResult(True, dim, eig, f"beta is positive definite on the {dim}-dimensional common null space of the alpha_i{shown}")
    return FinslerResult(
        False,
        dim,
        eig,
        f"beta is not positive definite on the {dim}-dimensional common null space of the alpha_i"
        f"{shown}, where no gain acts",
    )


@dataclass(frozen=True)
class TwoByTwo:
    """The paper's 2x2 one-gain analysis: cases (14), rho and the bound (15)."""

    cases: tuple[Case, ...]
    rho: sp.Expr
    det_beta: sp.Expr
    bound15: sp.Expr | None  # None when no gain exists (rho <= 0 or beta < 0)
    terms: tuple[tuple[str, sp.Expr], ...]  # the terms whose max is (15)
    decided: bool

    @property
    def case(self) -> Case | None:
        """The first case that holds (None when undecided)."""
        return self.cases[0] if self.cases else None


def classify_2x2(alpha: sp.Matrix, beta: sp.Matrix) -> TwoByTwo:
    """Classify ``k alpha + beta`` (2x2, alpha rank one) as in (14) and bound k by (15).

    Every case of (14) that holds is reported (they overlap on boundaries).  When
    beta > 0 the case is ``PD`` (any k > 0), when beta < 0 it is ``infeasible``.
    The bound needs rho > 0; a term with a1 = 0 or a3 = 0 drops out (the
    matching diagonal entry of beta must then be positive).
    """
    a1, a2, a3 = alpha[0, 0], alpha[0, 1], alpha[1, 1]
    b1, b2, b3 = beta[0, 0], beta[0, 1], beta[1, 1]
    symbolic = any(e.free_symbols for e in [*alpha, *beta])
    if symbolic:
        rho, det = tidy(a1 * b3 + a3 * b1 - 2 * a2 * b2), tidy(b1 * b3 - b2**2)
    else:
        rho, det = sp.expand(a1 * b3 + a3 * b1 - 2 * a2 * b2), sp.expand(b1 * b3 - b2**2)
    sc = _scale(beta)
    s_b1, s_b3, s_det = sign_of(b1, sc), sign_of(b3, sc), sign_of(det, sc * sc)
    s_prod = None if s_b1 is None or s_b3 is None else s_b1 * s_b3
    s_rho = sign_of(rho, sc * max(_scale(alpha), 1e-300))
    decided = None not in (s_b1, s_b3, s_det, s_prod, s_rho)
    cases: list[Case] = []
    if decided:
        assert s_b1 is not None and s_b3 is not None and s_det is not None and s_prod is not None
        if s_det > 0 and s_b1 > 0:
            cases.append(Case.PD)
        elif s_det > 0 and s_b1 < 0:
            cases.append(Case.ND)
        else:
            if s_b1 <= 0 and s_b3 <= 0 and s_det <= 0:
                cases.append(Case.A1)
            if s_b1 >= 0 and s_b3 >= 0 and s_det <= 0:
                cases.append(Case.A2)
            if s_prod <= 0:
                cases.append(Case.A3)
    terms: list[tuple[str, sp.Expr]] = []
    bound: sp.Expr | None = None
    if decided and s_rho is not None and s_rho > 0 and Case.ND not in cases:
        det_term = sp.cancel((b2**2 - b1 * b3) / rho)
        terms.append(("(beta2^2 - beta1 beta3)/rho", det_term))
        if Case.A1 in cases or Case.A3 in cases:
            ascale = _scale(alpha)
            if sign_of(a1, ascale) != 0:
                terms.insert(0, ("-beta1/alpha1", sp.cancel(-b1 / a1)))
            if sign_of(a3, ascale) != 0:
                terms.insert(1 if len(terms) > 1 else 0, ("-beta3/alpha3", sp.cancel(-b3 / a3)))
        if Case.PD in cases:
            bound = sp.S.Zero
        else:
            vals = [t for _, t in terms]
            bound = vals[0] if len(vals) == 1 else sp.Max(*vals)
            if not any(v.free_symbols for v in vals):
                bound = max(vals, key=lambda v: float(sp.N(v, 30)))
    return TwoByTwo(tuple(cases), rho, det, bound, tuple(terms), decided)


@dataclass(frozen=True)
class ExactBound:
    """inf{k : k alpha + beta > 0}; ``feasible`` False when no k works."""

    feasible: bool | None
    bound: sp.Expr | float | None
    detail: str


def exact_bound(alpha: sp.Matrix, beta: sp.Matrix) -> ExactBound:
    """The exact one-gain bound by the null-space / Schur-complement formula.

    With ``A = R Lam R^T`` (R spanning range(A)) and N spanning null(A),
    ``kA + B > 0`` iff ``B_NN = N^T B N > 0`` and ``k Lam + S0 > 0`` with
    ``S0 = R^T B R - R^T B N B_NN^-1 N^T B R``; the bound is
    ``lambda_max(-Lam^-1/2 S0 Lam^-1/2)``.  For rational rank-one
    ``alpha = a a^T`` it is computed exactly as ``-S0 / (u^T alpha u)`` with u = alpha[:, j] in the
    (non-orthonormal) basis ``[a, N]``.
    """
    step("exact bound")
    n = beta.shape[0]
    if _all_exact(alpha, beta) or any(e.free_symbols for e in [*alpha, *beta]):
        if alpha.rank() == 1:
            # alpha = a a^T; u = alpha[:, j] is parallel to a and rational, with
            # u^T alpha u = |u|^4 / alpha_jj, so no square root is needed.
            j = next(i for i in range(n) if alpha[i, i] != 0)
            u = alpha[:, j]
            lam = (u.T * alpha * u)[0, 0]
            Nb = alpha.nullspace()
            if not Nb:
                S0 = (u.T * beta * u)[0, 0]
                return ExactBound(True, sp.cancel(-S0 / lam), "alpha has full rank")
            N = sp.Matrix.hstack(*Nb)
            BNN = N.T * beta * N
            pd = positive_definite(BNN)
            if pd is None:
                return ExactBound(None, None, "beta on null(alpha) depends on free parameters")
            if not pd:
                return ExactBound(False, None, "beta is not positive definite on null(alpha): no k satisfies (8)")
            S0 = (u.T * beta * u - u.T * beta * N * BNN.inv() * N.T * beta * u)[0, 0]
            return ExactBound(True, sp.cancel(-S0 / lam), "null-space / Schur complement (exact)")
    A, B = to_numpy(alpha), to_numpy(beta)
    w, V = np.linalg.eigh((A + A.T) / 2)
    tol = REL_TOL * max(1.0, float(np.max(np.abs(w))))
    R, lam = V[:, w > tol], w[w > tol]
    Nn = V[:, w <= tol]
    if lam.size == 0:
        pd = bool(np.linalg.eigvalsh(B)[0] > REL_TOL * _scale(beta))
        return ExactBound(pd, -np.inf if pd else None, "alpha is zero: the gain does not act")
    if Nn.shape[1]:
        BNN = Nn.T @ B @ Nn
        ev = np.linalg.eigvalsh(BNN)
        if ev[0] <= REL_TOL * _scale(beta):
            return ExactBound(False, None, "beta is not positive definite on null(alpha): no k satisfies (8)")
        S0 = R.T @ B @ R - R.T @ B @ Nn @ np.linalg.solve(BNN, Nn.T @ B @ R)
    else:
        S0 = R.T @ B @ R
    Li = np.diag(lam**-0.5)
    kstar = float(np.max(np.linalg.eigvalsh(-Li @ S0 @ Li)))
    # Within rounding of 0 it is 0 (numeric.exact_bound does the same), so the probe is 1.
    if abs(kstar) <= REL_TOL * max(1.0, _scale(beta)) / float(np.min(lam)):
        kstar = 0.0
    return ExactBound(True, kstar, "null-space / Schur complement (float)")


def min_eig(C: sp.Matrix) -> float:
    """Smallest eigenvalue of a grounded symmetric matrix."""
    A = to_numpy(C)
    return float(np.linalg.eigvalsh((A + A.T) / 2)[0])


@dataclass(frozen=True)
class RawClassification:
    """``idapbc classify`` on raw matrices: the 2x2 analysis and the exact bound."""

    alpha: sp.Matrix
    beta: sp.Matrix
    two_by_two: TwoByTwo | None
    exact: ExactBound
    finsler: FinslerResult

    @property
    def feasible(self) -> bool | None:
        """Whether some k > 0 satisfies ``k alpha + beta > 0``."""
        return self.exact.feasible

    @property
    def bound(self) -> sp.Expr | float | None:
        """The infimum of admissible k, clipped at 0 (``k > bound``)."""
        b = self.exact.bound
        if b is None:
            return None
        val = float(sp.N(b, 30)) if isinstance(b, sp.Basic) else float(b)
        return b if val > 0 else sp.S.Zero


def matrix_from_text(text: str, what: str) -> sp.Matrix:
    """A numeric matrix from option text such as ``'[[1, 5/9], [5/9, 25/81]]'``."""
    from ..base.errors import ExpressionError, Problem, SpecError
    from ..model.expr import parse_expression
    from ..model.spec import parse_matrix_text

    rows = parse_matrix_text(text, what)
    out = []
    problems = []
    for row in rows:
        vals = []
        for s in row:
            assert s.value is not None
            try:
                vals.append(sp.Rational(s.value) if s.is_number else parse_expression(s.value, {}, exact_decimals=True))
            except ExpressionError as exc:
                problems.append(Problem(f"{what}: {exc.message}", s.text_pos.shifted(exc.col_offset)))
                vals.append(sp.S.Zero)
        out.append(vals)
    if problems:
        raise SpecError(problems)
    return sp.Matrix(out)


def classify_raw(alpha_text: str, beta_text: str) -> RawClassification:
    """Classify ``k alpha + beta > 0`` for matrices given as text.

    Raises
    ------
    UsageError
        When the matrices are not square of one size, beta is not symmetric or
        alpha is not positive semidefinite.
    """
    from ..base.errors import UsageError

    A = matrix_from_text(alpha_text, "--alpha")
    B = matrix_from_text(beta_text, "--beta")
    if A.shape[0] != A.shape[1] or B.shape != A.shape:
        raise UsageError(f"--alpha is {A.shape[0]}x{A.shape[1]} and --beta is {B.shape[0]}x{B.shape[1]}: expected two square matrices of one size")
    for name, Mx in (("--alpha", A), ("--beta", B)):
        if any(sp.expand(Mx[i, j] - Mx[j, i]) != 0 for i in range(Mx.shape[0]) for j in range(i)):
            raise UsageError(f"{name} is not symmetric")
    ev = np.linalg.eigvalsh(to_numpy(A))
    if ev[0] < -REL_TOL * max(1.0, float(np.max(np.abs(ev)))):
        raise UsageError(f"--alpha is not positive semidefinite: eigenvalues {', '.join(f'{x:.6g}' for x in ev)}")
    tbt = None
    if A.shape == (2, 2):
        if _all_exact(A) and A.det() != 0:
            raise UsageError(f"--alpha must have rank one as in (13) (a1 a3 = a2^2); its determinant is {A.det()}")
        tbt = classify_2x2(A, B)
    return RawClassification(A, B, tbt, exact_bound(A, B), finsler([A], B))


def per_gain_infimum(alphas: list[sp.Matrix], beta: sp.Matrix) -> list[ExactBound]:
    """For each gain, inf k_i over all choices of the other gains (>= 0, free to grow).

    Large k_j only add positive semidefinite terms, so letting them grow is
    never worse; by Finsler's lemma applied to the others, some k_j make
    ``C(k) > 0`` iff ``N^T (k_i alpha_i + beta) N > 0`` on
    ``N = ∩_{j != i} null(alpha_j)``.  The infimum is therefore the exact
    one-gain bound of the restricted pair, with no SDP and no margin.
    """
    out: list[ExactBound] = []
    n = beta.shape[0]
    exact = _all_exact(beta, *alphas)
    symbolic = any(e.free_symbols for m in (beta, *alphas) for e in m)
    # Inexact entries: a restricted alpha within float noise of the alphas' scale is zero.
    alpha_scale = 1.0 if exact or symbolic else max(float(np.max(np.abs(to_numpy(a)))) for a in alphas) or 1.0
    for i, ai in enumerate(alphas):
        others = [a for j, a in enumerate(alphas) if j != i]
        if others:
            if exact:
                basis = sp.Matrix.vstack(*others).nullspace()
                N = sp.Matrix.hstack(*basis) if basis else sp.zeros(n, 0)
            else:
                A = to_numpy(sp.Matrix.vstack(*others))
                _, sv, vt = np.linalg.svd(A)
                rank = int((sv > REL_TOL * max(1.0, sv[0] if sv.size else 1.0) * n).sum())
                N = sp.Matrix(vt[rank:].T)
        else:
            N = sp.eye(n)
        if N.shape[1] == 0:
            out.append(ExactBound(True, sp.S.NegativeInfinity, "the other gains alone can satisfy (8)"))
            continue
        a_r, b_r = N.T * ai * N, N.T * beta * N
        if exact or symbolic:
            no_action = all(e == 0 for e in a_r)
        else:
            no_action = float(np.max(np.abs(to_numpy(a_r)))) <= REL_TOL * alpha_scale * n
        if no_action:
            pd = positive_definite(b_r)
            out.append(ExactBound(pd, sp.S.NegativeInfinity if pd else None, "this gain does not act where the others cannot"))
            continue
        out.append(exact_bound(a_r, b_r))
    return out
