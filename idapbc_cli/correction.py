"""The exactness correction: a constant C that makes condition (8) sufficient.

This module owns the mathematics of docs/method.md, "The exactness
correction", and nothing that renders or orchestrates it:

* The law may subtract ``c(q) = C (q - q_d)`` (C constant, m x n) from the
  input of (3).  ``G c`` lies in the range of G, so the PDEs (5) and (6) are
  untouched; the linearized stiffness becomes ``Md M^-1 H + D + G C`` and the
  Jacobian of the virtual field ``J_C = M Md^-1 (D + G C)``.
* When ``J_C`` is symmetric, the linearization is port-Hamiltonian with
  Hessian ``sum_i k_i alpha_i + J_C``: condition (8) with ``beta_C = J_C`` is
  sufficient.  "``J_C`` symmetric" is linear in C; writing ``P = M Md^-1 G``
  it reads ``skew(P C) = -skew(J)``.
* :func:`min_norm_correction` solves that linear system in the least-squares
  sense with the minimum Frobenius norm (``vec C = A^T y`` with
  ``(A A^T)^2 y = A A^T b``, exact over the rationals), or in floats with the
  pseudo-inverse; :func:`validate_correction` judges a C the user gives;
  :func:`batched_correction` does the same for stacks of designs (sweeps).
* A solution exists iff ``X = Jg M^-1 Md G_perp^T`` is symmetric (always when
  n - m = 1).  When it is not, :func:`target_inertia` solves, with cvxpy and
  Clarabel, for the ``M_d(q_d)`` closest to the given one with ``M_d > 0`` and
  ``X`` symmetric positive definite, and verifies the answer with numpy.
* :func:`judge` reruns Finsler's test, the case and bound (15), the exact
  bound, the per-gain infima and the gain LMI with ``beta_C`` in place of
  beta (the functions of :mod:`idapbc_cli.classify` and :mod:`idapbc_cli.lmi`,
  not copies); :func:`corrected_linearization` builds and assesses the
  corrected closed loop with :mod:`idapbc_cli.closed_loop`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike, NDArray

from .classify import (
    ExactBound,
    FinslerResult,
    TwoByTwo,
    classify_2x2,
    exact_bound,
    finsler,
    per_gain_infimum,
)
from .condition import ConditionMatrices
from .errors import UsageError
from .exact import REL_TOL, is_exact, to_numpy

if TYPE_CHECKING:
    from .closed_loop import Linearization
    from .lmi import LmiResult
    from .model import System

__all__ = [
    "BatchedCorrection",
    "CorrectedCondition",
    "CorrectedVerdict",
    "Correction",
    "CorrectionSource",
    "CorrectionStatus",
    "CorrectionAnalysis",
    "TargetInertia",
    "analyse",
    "batched_correction",
    "correct",
    "corrected_linearization",
    "corrected_verdict",
    "correction_for",
    "existence_matrix",
    "judge",
    "min_norm_correction",
    "target_inertia",
    "validate_correction",
]

FloatArray = NDArray[np.float64]

#: A float skew residual or asymmetry within ``RESIDUAL_RTOL`` of its scale counts as zero.
RESIDUAL_RTOL = 1e-9
#: Relative singular-value cutoff of the float least-norm solves.
PINV_RTOL = 1e-10
#: Default relative margin of the target-inertia LMI (``M_d >= eps I``, ``X >= eps I``).
TARGET_MARGIN_REL = 1e-3


class CorrectionStatus(StrEnum):
    """What a correction achieves."""

    EXACT = "exact"
    """``J_C`` is symmetric: condition (8) with ``beta_C = J_C`` is sufficient."""
    NONE_EXISTS = "none-exists"
    """No C makes ``J_C`` symmetric for this M_d (``Jg M^-1 M_d G_perp^T`` is not symmetric)."""
    NOT_SYMMETRIC = "not-symmetric"
    """The C given by the user leaves ``J_C`` non-symmetric (another C may work)."""


class CorrectionSource(StrEnum):
    """Where C comes from."""

    MIN_NORM = "min-norm"
    GIVEN = "given"


@dataclass(frozen=True)
class TargetInertia:
    """The ``M_d(q_d)`` a redesign should aim at when no correction exists.

    Attributes
    ----------
    found : bool
        True when the solver returned an M_d and numpy verified it: ``M_d > 0``,
        ``X = Jg M^-1 M_d G_perp^T`` symmetric (relative asymmetry <= 1e-9)
        and ``X > 0``.
    Md : tuple of tuple of float or None
        The target ``M_d(q_d)`` (symmetric, n x n).
    Md_eigenvalues, X_eigenvalues : tuple of float
        Verified eigenvalues (ascending) of the target and of ``sym(X)``.
    asymmetry : float or None
        ``||X - X^T||_F / 2`` at the target (after an exact projection onto the
        symmetric subspace, so it is rounding only).
    distance : float or None
        ``||M_d - M_d,given||_F`` (the objective).
    margin, margin_X : float
        The ``eps`` of ``M_d >= eps I`` (units of M_d) and of ``sym(X) >= eps_X I``.
    solver, status : str
        Which solver answered, and its raw cvxpy status.
    reason : str
        One sentence for the user.
    """

    found: bool
    Md: tuple[tuple[float, ...], ...] | None
    Md_eigenvalues: tuple[float, ...]
    X_eigenvalues: tuple[float, ...]
    asymmetry: float | None
    distance: float | None
    margin: float
    margin_X: float
    solver: str
    status: str
    reason: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form (plain lists and floats)."""
        return {
            "found": self.found,
            "Md": None if self.Md is None else [list(r) for r in self.Md],
            "Md_eigenvalues": list(self.Md_eigenvalues),
            "X_eigenvalues": list(self.X_eigenvalues),
            "asymmetry": self.asymmetry,
            "distance": self.distance,
            "margin": self.margin,
            "margin_X": self.margin_X,
            "solver": self.solver,
            "status": self.status,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class Correction:
    """A correction ``u_C = u - C (q - q_d)`` and what it does to J at q_d.

    Attributes
    ----------
    status : CorrectionStatus
        EXACT when ``J_C`` is symmetric.
    source : CorrectionSource
        MIN_NORM (computed) or GIVEN (validated).
    C : sympy.Matrix, m x n
        The correction gain: exact rationals when ``exact``, else sympy Floats.
        For NONE_EXISTS it is the least-squares C (the best that can be done).
    J : sympy.Matrix, n x n
        ``J_C = M Md^-1 (D + G C)``.
    beta : sympy.Matrix, n x n
        ``(J_C + J_C^T)/2``: for EXACT the ``beta_C`` of the corrected condition (8).
    skew_residual : float
        ``||(J_C - J_C^T)/2||_F`` (exactly 0.0 for EXACT with rational inputs).
    exact : bool
        True when every input entry is rational, so C, J and beta are exact.
    asymmetry : float
        ``||X - X^T||_F / 2`` with ``X = Jg M^-1 Md G_perp^T``; zero iff some C exists.
    reason : str or None
        Why there is no (valid) correction; None for EXACT.
    target : TargetInertia or None
        For NONE_EXISTS (when asked for): the ``M_d(q_d)`` to aim at.
    """

    status: CorrectionStatus
    source: CorrectionSource
    C: sp.Matrix
    J: sp.Matrix
    beta: sp.Matrix
    skew_residual: float
    exact: bool
    asymmetry: float
    reason: str | None = None
    target: TargetInertia | None = None

    @property
    def exists(self) -> bool:
        """True when ``J_C`` is symmetric, i.e. (8) with ``beta_C`` is sufficient."""
        return self.status is CorrectionStatus.EXACT

    def C_float(self) -> FloatArray:
        """C as an (m, n) float array."""
        return to_numpy(self.C).reshape(self.C.shape)

    def C_text(self) -> list[list[str]] | None:
        """C as rows of exact strings (``'1300/53'``), or None when inexact."""
        if not self.exact:
            return None
        return [[str(self.C[i, j]) for j in range(self.C.shape[1])] for i in range(self.C.shape[0])]

    def as_dict(self) -> dict[str, Any]:
        """JSON form: ``{exists, status, source, C, C_exact, beta, skew_residual, asymmetry, reason, target}``."""
        Cf = self.C_float()
        return {
            "exists": self.exists,
            "status": self.status.value,
            "source": self.source.value,
            "C": [[float(x) for x in row] for row in Cf.tolist()],
            "C_exact": self.C_text(),
            "beta": [[float(x) for x in row] for row in to_numpy(self.beta).tolist()],
            "skew_residual": self.skew_residual,
            "asymmetry": self.asymmetry,
            "reason": self.reason,
            "target": None if self.target is None else self.target.as_dict(),
        }


# --------------------------------------------------------------------------- helpers


def _inputs_exact(cm: ConditionMatrices) -> bool:
    return all(is_exact(e) for Mx in (cm.M, cm.Md, cm.Md_inv, cm.G, cm.D, cm.Jg, cm.G_perp) for e in Mx)


def _require_numeric(cm: ConditionMatrices) -> None:
    free = sorted(
        {str(x) for Mx in (cm.M, cm.Md_inv, cm.G, cm.D, cm.Jg, cm.G_perp) for e in Mx for x in e.free_symbols}
    )
    if free:
        raise UsageError(
            f"the exactness correction needs numeric parameters; free: {', '.join(free)}"
        )


def _skew_system_rows(n: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n) for j in range(i + 1, n)]


def _skew_system(P: sp.Matrix, J: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix]:
    """``A vec(C) = b`` for ``skew(J + P C) = 0``; ``vec`` is row-major (index a*n + l)."""
    n, m = P.shape
    rows = _skew_system_rows(n)
    A = sp.zeros(len(rows), m * n)
    b = sp.zeros(len(rows), 1)
    for r, (i, j) in enumerate(rows):
        for a in range(m):
            A[r, a * n + j] += P[i, a]
            A[r, a * n + i] -= P[j, a]
        b[r] = J[j, i] - J[i, j]
    return A, b


def _min_norm_lstsq_exact(A: sp.Matrix, b: sp.Matrix) -> sp.Matrix:
    """The minimum-norm least-squares solution of ``A x = b``, exactly.

    ``x = A^T y`` lies in the row space of A, and ``A^T (A A^T y - b) = 0`` is
    equivalent to ``K (K y - b) = 0`` with ``K = A A^T`` (``K w = 0`` iff
    ``A^T w = 0``); that system is always consistent, and every solution y
    gives the same x, so the free parameters of y are set to zero.
    """
    if A.shape[0] == 0:
        return sp.zeros(A.shape[1], 1)
    K = A * A.T
    y, params = (K * K).gauss_jordan_solve(K * b)
    if params.shape[0]:
        y = y.xreplace({p: 0 for p in params})
    return A.T * y


def _fro(Mx: sp.Matrix) -> float:
    return float(np.linalg.norm(to_numpy(Mx))) if Mx.shape[0] * Mx.shape[1] else 0.0


def existence_matrix(cm: ConditionMatrices) -> sp.Matrix:
    """``X = Jg M^-1 M_d G_perp^T`` at q_d, (n-m) x (n-m).

    Some C makes ``J_C`` symmetric iff X is symmetric (a 1 x 1 X always is);
    with a full set of invariants, Finsler's test is ``sym(X) > 0``.

    Parameters
    ----------
    cm
        Condition matrices at q_d.

    Returns
    -------
    sympy.Matrix
    """
    X = cm.Jg * cm.M.inv() * cm.Md * cm.G_perp.T
    return X.applyfunc(sp.expand) if _inputs_exact(cm) else X


def _asymmetry(X: sp.Matrix, exact: bool) -> tuple[float, bool]:
    """``(||X - X^T||_F / 2, is zero)``; exact when the entries are rational."""
    Sx = (X - X.T) / 2
    val = _fro(Sx)
    if exact:
        return val, all(sp.expand(e) == 0 for e in Sx)
    return val, val <= RESIDUAL_RTOL * max(_fro(X), 1e-300)


def _finish(
    cm: ConditionMatrices,
    C: sp.Matrix,
    source: CorrectionSource,
    exact: bool,
    *,
    with_target: bool,
    margin_rel: float,
) -> Correction:
    P = cm.M * cm.Md_inv * cm.G
    JC = cm.J + P * C
    if exact:
        JC = JC.applyfunc(sp.expand)
    skew = (JC - JC.T) / 2
    residual = _fro(skew)
    if exact:
        symmetric = all(e == 0 for e in skew)
    else:
        scale = max(_fro(cm.J), _fro(P) * _fro(C), 1e-300)
        symmetric = residual <= RESIDUAL_RTOL * scale
    beta = ((JC + JC.T) / 2).applyfunc(sp.expand) if exact else (JC + JC.T) / 2
    asym, asym_zero = _asymmetry(existence_matrix(cm), exact)
    if symmetric:
        return Correction(CorrectionStatus.EXACT, source, C, JC, beta, 0.0 if exact else residual, exact, asym)
    if asym_zero:
        if source is CorrectionSource.MIN_NORM and exact:
            raise RuntimeError(
                "internal error: the exact minimum-norm correction leaves J_C non-symmetric"
                " although Jg M^-1 M_d G_perp^T is symmetric; please report this"
            )
        if source is CorrectionSource.MIN_NORM:
            reason = (
                f"the float least-norm solve left |skew J_C| = {residual:.4g}, above its tolerance"
                " (ill-conditioned data): no correction is claimed"
            )
            return Correction(CorrectionStatus.NOT_SYMMETRIC, source, C, JC, beta, residual, exact, asym, reason)
        reason = (
            f"the given C leaves J_C = M M_d^-1 (D + G C) non-symmetric at q_d"
            f" (|skew J_C| = {residual:.4g}); the minimum-norm C would make it symmetric"
        )
        return Correction(CorrectionStatus.NOT_SYMMETRIC, source, C, JC, beta, residual, exact, asym, reason)
    X = existence_matrix(cm)
    reason = (
        f"no C makes J_C symmetric for this M_d: Jg M^-1 M_d G_perp^T is not symmetric at q_d"
        f" (|X - X^T|/2 = {asym:.4g}, |X| = {_fro(X):.4g}); change M_d(q_d)"
    )
    if source is CorrectionSource.GIVEN:
        reason = f"the given C leaves J_C non-symmetric (|skew J_C| = {residual:.4g}), and {reason}"
    target = target_inertia(cm, margin_rel=margin_rel) if with_target else None
    return Correction(CorrectionStatus.NONE_EXISTS, source, C, JC, beta, residual, exact, asym, reason, target)


# --------------------------------------------------------------------------- exact route


def min_norm_correction(
    cm: ConditionMatrices, *, with_target: bool = True, margin_rel: float = TARGET_MARGIN_REL
) -> Correction:
    """The minimum Frobenius-norm C with ``J_C = M Md^-1 (D + G C)`` symmetric.

    Exact (rational in, rational out) when every entry of M, M_d, G, G_perp and
    Jg at q_d is rational; otherwise the same least-norm solve in floats.  When
    no C exists, C is the least-squares one, the status is NONE_EXISTS and
    (with ``with_target``) the target ``M_d(q_d)`` LMI is solved.

    Parameters
    ----------
    cm
        Condition matrices at q_d (numeric: no free parameters).
    with_target
        Solve for a target M_d(q_d) when no correction exists.
    margin_rel
        Relative margin of the target LMI (see :func:`target_inertia`).

    Returns
    -------
    Correction

    Raises
    ------
    UsageError
        When free parameters remain in the matrices.
    """
    _require_numeric(cm)
    n, m = cm.G.shape
    exact = _inputs_exact(cm)
    if n == m or all(e == 0 for e in cm.skew):
        # J is already symmetric (or there is no unmatched field): C = 0, exactly.
        C = sp.zeros(m, n)
        exact = all(is_exact(e) for e in cm.J)
    elif exact:
        P = cm.M * cm.Md_inv * cm.G
        A, b = _skew_system(P, cm.J)
        x = _min_norm_lstsq_exact(A, b)
        C = sp.Matrix(m, n, list(x.applyfunc(sp.cancel)))
    else:
        res = batched_correction(
            to_numpy(cm.M)[None], to_numpy(cm.Md)[None], to_numpy(cm.G)[None],
            to_numpy(cm.G_perp)[None], to_numpy(cm.Jg)[None],
        )
        C = sp.Matrix(res.C[0].tolist()).applyfunc(sp.Float)
    return _finish(cm, C, CorrectionSource.MIN_NORM, exact, with_target=with_target, margin_rel=margin_rel)


def validate_correction(
    cm: ConditionMatrices,
    C: sp.Matrix | ArrayLike,
    *,
    with_target: bool = False,
    margin_rel: float = TARGET_MARGIN_REL,
) -> Correction:
    """Judge a user-given C: is ``J_C = M Md^-1 (D + G C)`` symmetric at q_d?

    Parameters
    ----------
    cm
        Condition matrices at q_d (numeric).
    C
        The m x n correction gain; sympy rationals keep the judgement exact.
    with_target, margin_rel
        As in :func:`min_norm_correction` (used only when no C can exist).

    Returns
    -------
    Correction
        EXACT when ``J_C`` is symmetric; NOT_SYMMETRIC when it is not but some
        other C would do; NONE_EXISTS when no C can.

    Raises
    ------
    UsageError
        When C has the wrong shape or a non-finite entry, or free parameters remain.
    """
    _require_numeric(cm)
    n, m = cm.G.shape
    Cm = C if isinstance(C, sp.MatrixBase) else sp.Matrix(np.asarray(C, dtype=float).tolist())
    Cm = sp.Matrix(Cm)
    if Cm.shape != (m, n):
        raise UsageError(f"the correction C must be {m} x {n} (m x n), got {Cm.shape[0]} x {Cm.shape[1]}")
    for e in Cm:
        if e.free_symbols or not e.is_finite:
            raise UsageError(f"the correction C must have finite numeric entries, found {e}")
    exact = _inputs_exact(cm) and all(is_exact(e) for e in Cm)
    if not exact:
        Cm = Cm.applyfunc(lambda e: sp.Float(float(e)))
    return _finish(cm, Cm, CorrectionSource.GIVEN, exact, with_target=with_target, margin_rel=margin_rel)


def correct(
    cm: ConditionMatrices,
    C: sp.Matrix | ArrayLike | None = None,
    *,
    with_target: bool = True,
    margin_rel: float = TARGET_MARGIN_REL,
) -> Correction:
    """One entry point for callers: the minimum-norm C, or the validation of a given one.

    Parameters
    ----------
    cm
        Condition matrices at q_d (numeric).
    C
        None (``correction: min-norm``) or the user's m x n matrix.
    with_target, margin_rel
        Solve for a target M_d(q_d) when no C can exist (see :func:`target_inertia`).

    Returns
    -------
    Correction
    """
    if C is None:
        return min_norm_correction(cm, with_target=with_target, margin_rel=margin_rel)
    return validate_correction(cm, C, with_target=with_target, margin_rel=margin_rel)


# --------------------------------------------------------------------------- batched route


@dataclass(frozen=True)
class BatchedCorrection:
    """The minimum-norm correction for a stack of N designs (float).

    Attributes
    ----------
    C : ndarray, (N, m, n)
    J : ndarray, (N, n, n)
        ``J_C``.
    beta : ndarray, (N, n, n)
        ``(J_C + J_C^T)/2``.
    skew_residual : ndarray, (N,)
        ``||(J_C - J_C^T)/2||_F``.
    asymmetry : ndarray, (N,)
        ``||X - X^T||_F / 2`` with ``X = Jg M^-1 Md G_perp^T``.
    exists : ndarray of bool, (N,)
        Residual within ``RESIDUAL_RTOL`` of its scale.
    """

    C: FloatArray
    J: FloatArray
    beta: FloatArray
    skew_residual: FloatArray
    asymmetry: FloatArray
    exists: NDArray[np.bool_]


def batched_correction(
    M: ArrayLike, Md: ArrayLike, G: ArrayLike, G_perp: ArrayLike, Jg: ArrayLike
) -> BatchedCorrection:
    """Minimum-norm corrections for N designs at once (batched pseudo-inverse).

    Parameters
    ----------
    M, Md : array_like, (N, n, n)
        Inertia and desired inertia at q_d.
    G : array_like, (N, n, m)
    G_perp : array_like, (N, n - m, n)
    Jg : array_like, (N, n - m, n)

    Returns
    -------
    BatchedCorrection
        The same C and ``beta_C`` as :func:`min_norm_correction`, in floats.
    """
    M_, Md_, G_ = (np.asarray(a, dtype=float) for a in (M, Md, G))
    Gp, Jg_ = np.asarray(G_perp, dtype=float), np.asarray(Jg, dtype=float)
    N, n, m = G_.shape
    eye = np.broadcast_to(np.eye(n), (N, n, n))
    Mdinv = np.linalg.solve(Md_, eye)
    Minv = np.linalg.solve(M_, eye)
    if n > m:
        Gpt = np.swapaxes(Gp, 1, 2)
        D = Gpt @ np.linalg.solve(Gp @ Gpt, Jg_)
    else:
        D = np.zeros((N, n, n))
    J = M_ @ Mdinv @ D
    P = M_ @ Mdinv @ G_
    rows = _skew_system_rows(n)
    C = np.zeros((N, m, n))
    if rows and n > m:
        ii = np.array([i for i, _ in rows])
        jj = np.array([j for _, j in rows])
        A = np.zeros((N, len(rows), m, n))
        r = np.arange(len(rows))
        # A[r, a, j_r] += P[i_r, a];  A[r, a, i_r] -= P[j_r, a]
        A[:, r, :, jj] += np.moveaxis(P[:, ii, :], 1, 0)
        A[:, r, :, ii] -= np.moveaxis(P[:, jj, :], 1, 0)
        A2 = A.reshape(N, len(rows), m * n)
        b = J[:, jj, ii] - J[:, ii, jj]
        x = None
        if n - m == 1:
            # A has full row rank when G has (every skew matrix is reachable):
            # x = A^T (A A^T)^-1 b, faster than an SVD per point.
            A2t = np.swapaxes(A2, 1, 2)
            try:
                x = A2t @ np.linalg.solve(A2 @ A2t, b[..., None])
            except np.linalg.LinAlgError:  # a rank-deficient point in the batch
                x = None
        if x is None:
            x = np.linalg.pinv(A2, rcond=PINV_RTOL) @ b[..., None]
        C = x.reshape(N, m, n)
    JC = J + P @ C
    skew = (JC - np.swapaxes(JC, 1, 2)) / 2
    resid = np.linalg.norm(skew, axis=(1, 2))
    scale = np.maximum(
        np.maximum(np.linalg.norm(J, axis=(1, 2)), np.linalg.norm(P, axis=(1, 2)) * np.linalg.norm(C, axis=(1, 2))),
        1e-300,
    )
    if n > m:
        X = Jg_ @ Minv @ Md_ @ np.swapaxes(Gp, 1, 2)
        asym = np.linalg.norm((X - np.swapaxes(X, 1, 2)) / 2, axis=(1, 2))
    else:
        asym = np.zeros(N)
    beta = (JC + np.swapaxes(JC, 1, 2)) / 2
    return BatchedCorrection(C, JC, beta, resid, asym, resid <= RESIDUAL_RTOL * scale)


# --------------------------------------------------------------------------- target M_d(q_d)


def _svec_basis(n: int) -> list[FloatArray]:
    """An orthonormal basis (Frobenius) of the symmetric n x n matrices."""
    out = []
    for i in range(n):
        for j in range(i, n):
            E = np.zeros((n, n))
            if i == j:
                E[i, i] = 1.0
            else:
                E[i, j] = E[j, i] = 1.0 / math.sqrt(2.0)
            out.append(E)
    return out


def _project_symmetric_X(Md: FloatArray, R: FloatArray, Gp: FloatArray) -> FloatArray:
    """The nearest (Frobenius) symmetric matrix to ``Md`` with ``R Md Gp^T`` symmetric."""
    n = Md.shape[0]
    k = R.shape[0]
    basis = _svec_basis(n)
    pairs = _skew_system_rows(k)
    if not pairs:
        return (Md + Md.T) / 2
    L = np.array([[(R @ E @ Gp.T)[i, j] - (R @ E @ Gp.T)[j, i] for E in basis] for i, j in pairs])
    y = np.array([float(np.sum(E * Md)) for E in basis])
    y = y - np.linalg.pinv(L, rcond=PINV_RTOL) @ (L @ y)
    return np.asarray(sum(c * E for c, E in zip(y, basis, strict=True)), dtype=float)


def target_inertia(cm: ConditionMatrices, *, margin_rel: float = TARGET_MARGIN_REL) -> TargetInertia:
    """The ``M_d(q_d)`` closest to the given one for which a correction exists.

    Solves, with cvxpy and Clarabel (SCS as fallback),
    ``min ||M_d - M_d0||_F`` subject to ``M_d >= eps I``,
    ``X = Jg M^-1 M_d G_perp^T`` symmetric (a linear equality) and
    ``sym(X) >= eps_X I`` (an LMI).  The problem is homogeneous in M_d, so
    the margins fix the scale: ``eps = margin_rel ||M_d0||_2`` and
    ``eps_X = margin_rel ||Jg M^-1||_2 ||M_d0||_2 ||G_perp||_2``.  The answer is
    projected exactly onto ``{X symmetric}`` and then verified with numpy
    ``eigvalsh``; only a verified answer is ``found``.

    Parameters
    ----------
    cm
        Condition matrices at q_d (numeric).
    margin_rel
        The relative margin of both eigenvalue constraints.

    Returns
    -------
    TargetInertia
    """
    import cvxpy as cp

    Md0 = to_numpy(cm.Md)
    R = to_numpy(cm.Jg) @ np.linalg.inv(to_numpy(cm.M))
    Gp = to_numpy(cm.G_perp)
    n, k = Md0.shape[0], Gp.shape[0]
    s = float(np.linalg.norm(Md0, 2))
    r_s = float(np.linalg.norm(R, 2)) or 1.0
    g_s = float(np.linalg.norm(Gp, 2)) or 1.0
    eps = margin_rel * s
    eps_x = margin_rel * r_s * s * g_s
    Y = cp.Variable((n, n), symmetric=True)
    Rn, Gn = R / r_s, Gp / g_s
    X = Rn @ Y @ Gn.T
    cons = [Y >> margin_rel * np.eye(n), X == X.T, (X + X.T) / 2 >> margin_rel * np.eye(k)]
    prob = cp.Problem(cp.Minimize(cp.norm(Y - Md0 / s, "fro")), cons)
    status, solver = "not solved", "none"
    for name in ("CLARABEL", "SCS"):
        solver = name
        try:
            with warnings.catch_warnings():  # "may be inaccurate": the answer is verified below
                warnings.simplefilter("ignore")
                prob.solve(solver=name)
        except cp.error.SolverError:
            status = "solver_error"
            continue
        status = str(prob.status)
        if status in ("optimal", "infeasible"):
            break

    def missing(why: str) -> TargetInertia:
        return TargetInertia(False, None, (), (), None, None, eps, eps_x, solver, status, why)

    if status == "infeasible":
        return missing(
            f"{solver}: no M_d(q_d) > 0 makes Jg M^-1 M_d G_perp^T symmetric positive definite"
            f" (margin {margin_rel:g} relative): the unmatched gravity does not grow where V_dh cannot act"
        )
    if Y.value is None:
        return missing(f"no solver answer ({solver} status {status})")
    Md = _project_symmetric_X(np.asarray(Y.value, dtype=float) * s, R, Gp)
    Xv = R @ Md @ Gp.T
    md_eig = np.linalg.eigvalsh(Md)
    x_eig = np.linalg.eigvalsh((Xv + Xv.T) / 2)
    asym = float(np.linalg.norm((Xv - Xv.T) / 2))
    dist = float(np.linalg.norm(Md - Md0))
    ok = bool(md_eig[0] > 0 and x_eig[0] > 0 and asym <= RESIDUAL_RTOL * max(float(np.linalg.norm(Xv)), 1e-300))
    rows = tuple(tuple(float(x) for x in row) for row in Md.tolist())
    if not ok:
        return TargetInertia(
            False, rows, tuple(map(float, md_eig)), tuple(map(float, x_eig)), asym, dist, eps, eps_x, solver, status,
            f"{solver} reported {status} but verification failed (min eig M_d = {md_eig[0]:.3g},"
            f" min eig sym X = {x_eig[0]:.3g}, |skew X| = {asym:.3g})",
        )
    return TargetInertia(
        True, rows, tuple(map(float, md_eig)), tuple(map(float, x_eig)), asym, dist, eps, eps_x, solver, status,
        f"aim at this M_d(q_d) (distance {dist:.4g} from the given one): verified M_d > 0 and"
        f" Jg M^-1 M_d G_perp^T symmetric positive definite (min eigenvalues {md_eig[0]:.4g}, {x_eig[0]:.4g})",
    )


# --------------------------------------------------------------------------- judging the corrected design


@dataclass(frozen=True)
class CorrectedCondition:
    """Condition (8) with ``beta_C`` in place of beta, judged by the usual functions.

    Attributes
    ----------
    correction : Correction
        The (EXACT) correction judged.
    finsler : FinslerResult
        :func:`idapbc_cli.classify.finsler` on ``beta_C``.
    two_by_two : TwoByTwo or None
        :func:`idapbc_cli.classify.classify_2x2` (n = 2, one gain).
    exact : ExactBound or None
        :func:`idapbc_cli.classify.exact_bound` (one gain).
    infima : tuple of ExactBound or None
        :func:`idapbc_cli.classify.per_gain_infimum` (several gains).
    lmi : LmiResult or None
        :func:`idapbc_cli.lmi.solve_lmi`, least-effort gains (several gains).
    feasible : bool or None
        Whether some gains satisfy the corrected (8).
    lower : dict
        Gain -> infimum of the admissible values, clipped at 0 (exact sympy
        number where the inputs are rational); None when no value is admissible.
    """

    correction: Correction
    finsler: FinslerResult
    two_by_two: TwoByTwo | None
    exact: ExactBound | None
    infima: tuple[ExactBound, ...] | None
    lmi: LmiResult | None
    feasible: bool | None
    lower: dict[str, sp.Expr | float | None]

    def bounds_as_dict(self) -> dict[str, dict[str, Any]]:
        """Gain -> ``{lower, upper, strict, exact}``, the form of check's top-level ``bounds``.

        ``lower`` is None when no value is admissible; ``exact`` is the rational
        bound as text (``'36855/53'``, ``'0'``) or None when it is a float.
        """
        out: dict[str, dict[str, Any]] = {}
        for g, lo in self.lower.items():
            if lo is None:
                out[g] = {"lower": None, "upper": None, "strict": True, "exact": None}
                continue
            v = float(sp.N(lo, 30)) if isinstance(lo, sp.Basic) else float(lo)
            txt = str(lo) if isinstance(lo, sp.Basic) and is_exact(lo) else None
            out[g] = {"lower": v, "upper": None, "strict": True, "exact": txt}
        return out

    def probe(self) -> dict[str, float] | None:
        """Twice each lower bound (1 where it is 0); for several gains twice the LMI's gains.

        None when the design is infeasible or the LMI gave no verified gains.
        """
        if not self.feasible:
            return None
        names = list(self.lower)
        if len(names) > 1:
            if self.lmi is None or self.lmi.gains is None:
                return None
            return {g: (2 * k if k > 1e-9 else 1.0) for g, k in zip(names, self.lmi.gains, strict=True)}
        out: dict[str, float] = {}
        for g, lo in self.lower.items():
            if lo is None:
                return None
            v = float(sp.N(lo, 30)) if isinstance(lo, sp.Basic) else float(lo)
            out[g] = 2 * v if v > 0 else 1.0
        return out


def _psd(beta: sp.Matrix) -> bool:
    """``beta >= 0``: every principal minor >= 0 (exact for rationals), else numerically."""
    n = beta.shape[0]
    if all(is_exact(e) for e in beta):
        from itertools import combinations

        return all(beta.extract(list(ix), list(ix)).det() >= 0 for r in range(1, n + 1) for ix in combinations(range(n), r))
    ev = np.linalg.eigvalsh(to_numpy(beta))
    return bool(ev[0] >= -REL_TOL * max(float(np.max(np.abs(ev))), 1e-300))


def _clip(bound: sp.Expr | float | None, alpha: sp.Matrix, beta: sp.Matrix) -> sp.Expr | float | None:
    """The infimum clipped at 0, with float rounding noise of a zero bound removed.

    A float bound (classify's route for an alpha of rank > 1) is 0 when beta is
    positive semidefinite: then, given Finsler's test, every k > 0 satisfies (8)
    (``v^T (k alpha + beta) v = 0`` forces v into null(alpha) where beta > 0).
    """
    if bound is None:
        return None
    v = float(sp.N(bound, 30)) if isinstance(bound, sp.Basic) else float(bound)
    if v <= 0:
        return sp.S.Zero
    if not (isinstance(bound, sp.Basic) and is_exact(bound)):
        a = float(np.max(np.abs(to_numpy(alpha)))) or 1.0
        tiny = v <= math.sqrt(REL_TOL) * max(float(np.max(np.abs(to_numpy(beta)))), 1e-300) / a
        if tiny and _psd(beta):
            return sp.S.Zero
    return bound


def judge(cm: ConditionMatrices, correction: Correction) -> CorrectedCondition:
    """Condition (8) of the corrected design: Finsler, (15), exact bound, infima, LMI.

    Parameters
    ----------
    cm
        Condition matrices at q_d (alpha_i are unchanged by the correction).
    correction
        An EXACT correction (from :func:`min_norm_correction` or :func:`validate_correction`).

    Returns
    -------
    CorrectedCondition

    Raises
    ------
    ValueError
        When the correction is not EXACT (there is no sufficient condition to judge).
    RuntimeError
        When formula (15) and the exact bound disagree (an internal error).
    """
    if not correction.exists:
        raise ValueError(f"judge needs an exact correction, got status {correction.status.value}")
    beta = correction.beta
    alphas = [cm.alpha[g] for g in cm.gains]
    fin = finsler(alphas, beta)
    tbt: TwoByTwo | None = None
    ex: ExactBound | None = None
    infima: tuple[ExactBound, ...] | None = None
    lmi_res: LmiResult | None = None
    lower: dict[str, sp.Expr | float | None] = {}
    feasible = fin.feasible
    if len(cm.gains) == 1:
        g = cm.gains[0]
        ex = exact_bound(alphas[0], beta)
        lower[g] = _clip(ex.bound, alphas[0], beta) if ex.feasible else None
        feasible = ex.feasible
        if beta.shape == (2, 2):
            tbt = classify_2x2(alphas[0], beta)
            if tbt.bound15 is not None and ex.bound is not None:
                b15 = float(sp.N(tbt.bound15, 30))
                bx = float(sp.N(ex.bound, 30)) if isinstance(ex.bound, sp.Basic) else float(ex.bound)
                if abs(max(b15, 0.0) - max(bx, 0.0)) > 1e-9 * max(1.0, abs(bx)):
                    raise RuntimeError(
                        f"internal error: bound (15) = {b15} and the exact bound = {bx} disagree"
                        " for the corrected design; please report this"
                    )
    else:
        infima = tuple(per_gain_infimum(alphas, beta))
        for g, a, inf in zip(cm.gains, alphas, infima, strict=True):
            lower[g] = _clip(inf.bound, a, beta) if inf.feasible and inf.bound is not None else None
        if fin.feasible:
            from .lmi import solve_lmi

            lmi_res = solve_lmi([to_numpy(a) for a in alphas], to_numpy(beta), with_infimum=False)
    return CorrectedCondition(correction, fin, tbt, ex, infima, lmi_res, feasible, lower)


def corrected_linearization(
    cm: ConditionMatrices,
    correction: Correction,
    gains: Mapping[str, float],
    Kv: ArrayLike | None = None,
) -> Linearization:
    """The corrected closed loop at ``(q_d, 0)``, assessed at 50 digits.

    ``A_cl = [[0, M^-1], [-(Md M^-1 H + D + G C), -G Kv G^T Md^-1]]`` with
    ``H = sum_i k_i alpha_i``, built by :func:`idapbc_cli.closed_loop.linearize`
    and decided by :func:`idapbc_cli.closed_loop.assess`.

    Parameters
    ----------
    cm
        Condition matrices at q_d.
    correction
        The correction (any status: a non-symmetric one is judged as it is).
    gains
        Gain name -> value.
    Kv
        Damping injection (m x m); identity when None.

    Returns
    -------
    Linearization
    """
    from dataclasses import replace

    from .acl import exact_closed_loop
    from .closed_loop import assess, cm_linearize

    m = cm.G.shape[1]
    Kv_ = np.eye(m) if Kv is None else np.asarray(Kv, dtype=float)
    cmC = replace(cm, C=sp.Matrix(correction.C))
    A = cm_linearize(cmC, gains, Kv_)
    # Decided exactly when every entry is rational (the float gains as the exact binary
    # rationals they are), as for the paper's design; otherwise at 50 digits.
    Kv_exact = sp.Matrix(Kv) if isinstance(Kv, sp.MatrixBase) else sp.Matrix([[sp.Rational(float(x)) for x in row] for row in Kv_])
    exact_gains = {g: (v if isinstance(v, sp.Basic) else sp.Rational(float(v))) for g, v in gains.items()}
    exact = exact_closed_loop(cmC, exact_gains, Kv_exact)
    return assess(A, {g: float(v) for g, v in gains.items()}, Kv_, exact=exact)


# --------------------------------------------------------------------------- the file's correction, and the verdict


def correction_for(
    system: System, cm: ConditionMatrices, *, force: bool = False, with_target: bool = True
) -> Correction | None:
    """The correction to apply to ``system``: its ``correction:`` key, or the minimum-norm C when forced.

    docs/method.md, "The exactness correction": an explicit C must leave
    ``J_C = M M_d^-1 (D + G C)`` symmetric at q_d, or (8) with ``beta_C`` says
    nothing; such a C is an input error located at the ``correction:`` value.

    Parameters
    ----------
    system
        A built system; ``system.correction_spec`` is None, ``"min-norm"`` or an m x n C.
    cm
        Its condition matrices at q_d (numeric).
    force
        ``--correct``: use the minimum-norm C when the file has no key (an
        explicit C of the file still wins).

    Returns
    -------
    Correction or None
        None when the file has no key and ``force`` is False.  A min-norm
        correction may have status NONE_EXISTS (no C exists for this M_d); an
        explicit C is always EXACT.

    Raises
    ------
    SpecError
        An explicit C of the wrong shape, with free parameters, or that leaves
        J_C non-symmetric (``FILE:LINE:COL`` of the ``correction:`` value).
    """
    from .errors import Problem, SpecError

    spec = system.correction_spec
    if spec is None and not force:
        return None
    if spec is None or spec == "min-norm":
        return correct(cm, with_target=with_target)
    assert isinstance(spec, sp.MatrixBase)
    pos = system.spec.correction_pos
    n, m = cm.G.shape

    def bad(message: str) -> SpecError:
        return SpecError([Problem(f"correction: {message}", pos)])

    if spec.shape != (m, n):
        raise bad(
            f"C must be {m} x {n} (one row per input, one column per coordinate), got"
            f" {spec.shape[0]} x {spec.shape[1]}; write it as a list of rows, e.g. [[...]]"
        )
    C = sp.Matrix(spec).xreplace(system.param_values)
    free = sorted({str(x) for e in C for x in e.free_symbols})
    if free:
        raise bad(f"C must be numeric; free parameters: {', '.join(free)}")
    corr = validate_correction(cm, C)
    if not corr.exists:
        raise bad(str(corr.reason))
    return corr


@dataclass(frozen=True)
class CorrectedVerdict:
    """The verdict of the corrected law ``u_C = u - C (q - q_d)`` at given gains.

    Attributes
    ----------
    verdict : str
        ``"pass"``, ``"fail"`` or ``"inconclusive"`` (the values of check's Verdict).
    reason : str
        One sentence for the user.
    condition_holds : bool or None
        Whether ``sum_i k_i alpha_i + beta_C > 0`` at the gains (exact for rationals).
    linearization : Linearization
        The corrected closed loop at the gains (:func:`corrected_linearization`).
    condition : CorrectedCondition or None
        :func:`judge` of the correction (None when J_C is not symmetric).
    """

    verdict: str
    reason: str
    condition_holds: bool | None
    linearization: Linearization
    condition: CorrectedCondition | None


def _bounds_text(cond: CorrectedCondition | None) -> str:
    if cond is None:
        return ""
    parts = []
    for g, lo in cond.lower.items():
        v = None if lo is None else float(sp.N(lo, 30)) if isinstance(lo, sp.Basic) else float(lo)
        parts.append(f"no {g} works" if v is None else f"{g} > {v:.6g}")
    return ", ".join(parts)


def corrected_verdict(
    system: System,
    cm: ConditionMatrices,
    corr: Correction,
    gains: Mapping[str, float | sp.Expr],
    Kv: ArrayLike | None = None,
    *,
    condition: CorrectedCondition | None = None,
    at: str = "the given gains",
) -> CorrectedVerdict:
    """The verdict of the corrected design at exactly ``gains`` (check's rules, docs/method.md "Verdict").

    The one place this rule lives (``controller --correct`` uses it, and so
    should ``check --correct``):

    1. Condition (8) with ``beta_C = sym(J_C)`` must hold at the gains
       (decided exactly when the gains and beta_C are rational); else **fail**.
    2. The corrected closed loop is linearized at the gains
       (:func:`corrected_linearization`): hurwitz is **pass**; marginal is
       **pass** when J_C is symmetric (eta_C is exact, so Theorem 1's
       Lyapunov function exists; see "The exactness correction") and
       **inconclusive** otherwise; unstable is **fail**.

    Parameters
    ----------
    system
        The system (for names in messages).
    cm
        Its condition matrices at q_d.
    corr
        The correction applied (any status: a non-symmetric J_C is judged as it is).
    gains
        Gain name -> value (floats are converted to exact rationals for (8)).
    Kv
        Damping injection (m x m); None: the file's, else identity.
    condition
        ``judge(cm, corr)`` when the caller has it already (it is not recomputed).
    at
        How the reason names the gains (``"the probe"`` when they are not the user's).

    Returns
    -------
    CorrectedVerdict
    """
    from .exact import fmt_num, positive_definite

    if Kv is None:
        Kv = np.eye(cm.G.shape[1]) if system.Kv is None else to_numpy(system.Kv.xreplace(system.param_values))
    Kv_ = np.asarray(Kv, dtype=float).reshape(cm.G.shape[1], cm.G.shape[1])
    cond = (condition if condition is not None else judge(cm, corr)) if corr.exists else None
    exact_gains = {
        g: (sp.Rational(float(v)) if not isinstance(v, sp.Basic) else v) for g, v in gains.items()
    }
    Ck = sp.Matrix(corr.beta)
    for g in cm.gains:
        Ck = Ck + exact_gains[g] * cm.alpha[g]
    holds = positive_definite(Ck)
    lin = corrected_linearization(cm, corr, {g: float(v) for g, v in gains.items()}, Kv_)
    bounds = _bounds_text(cond)
    law = "with u_C = u - C (q - q_d)"
    if not corr.exists:
        law += f" (J_C not symmetric: |skew J_C| = {corr.skew_residual:.4g})"
    if holds is False:
        where = f" (it holds for {bounds})" if bounds else ""
        return CorrectedVerdict(
            "fail", f"{law}, condition (8) with beta_C fails at {at}{where}", holds, lin, cond
        )
    lead = f"{law}, condition (8) with beta_C holds" + (f" for {bounds}" if bounds else "")
    mre = fmt_num(lin.max_real_part, 3)
    st = lin.verdict.value
    if st == "hurwitz":
        return CorrectedVerdict("pass", f"{lead}; the corrected linearization is hurwitz at {at} (max Re = {mre})", holds, lin, cond)
    if st == "marginal":
        if corr.exists:
            return CorrectedVerdict(
                "pass",
                f"{lead}; the corrected linearization is marginal at {at}, and eta_C is exact"
                " (J_C symmetric): stable, not asymptotically",
                holds, lin, cond,
            )
        return CorrectedVerdict(
            "inconclusive", f"{lead}; the corrected linearization is marginal and J_C is not symmetric", holds, lin, cond
        )
    return CorrectedVerdict(
        "fail", f"{lead}, but the corrected closed loop is unstable at {at} (max Re = {mre})", holds, lin, cond
    )


# --------------------------------------------------------------------------- one call for check, report and the hint


@dataclass(frozen=True)
class CorrectionAnalysis:
    """Everything check, report and the hint line need about the corrected design.

    docs/method.md, "The exactness correction" and "Verdict": the correction,
    condition (8) with ``beta_C`` judged, the gains it is judged at, and the
    verdict of the corrected law there (from :func:`corrected_verdict`, the
    one place the rule lives).  Built by :func:`analyse`.

    Attributes
    ----------
    correction : Correction
        The correction (EXACT, or NONE_EXISTS / NOT_SYMMETRIC when no C is claimed).
    condition : CorrectedCondition or None
        :func:`judge` of the correction; None when no C exists.
    gains : dict or None
        Gain name -> float value the corrected design is judged at: the given
        gains, else :meth:`CorrectedCondition.probe`; None when there are none
        (no C, or no gains satisfy the corrected (8), or the LMI gave none).
    gains_given : bool
        True when ``gains`` are the caller's, False when they are the probe.
    corrected : CorrectedVerdict or None
        :func:`corrected_verdict` at ``gains``; None when ``gains`` is None.
    target : TargetInertia or None
        When no C exists: the ``M_d(q_d)`` a redesign should aim at (the LMI of
        :func:`target_inertia`); None otherwise.
    """

    correction: Correction
    condition: CorrectedCondition | None
    gains: dict[str, float] | None
    gains_given: bool
    corrected: CorrectedVerdict | None
    target: TargetInertia | None

    @property
    def exists(self) -> bool:
        """True when ``J_C`` is symmetric, so that (8) with ``beta_C`` is sufficient."""
        return self.correction.exists

    @property
    def verdict(self) -> str | None:
        """``"pass"``, ``"fail"`` or ``"inconclusive"`` for the corrected design; None when no C exists.

        None means there is no corrected design to judge: a caller judging
        ``--correct`` keeps the uncorrected verdict and shows :attr:`reason`.
        Without gains (no admissible value of the corrected (8), or no verified
        LMI gains) it is ``"fail"`` resp. ``"inconclusive"``.
        """
        if not self.exists:
            return None
        if self.corrected is not None:
            return self.corrected.verdict
        return "fail" if self.condition is not None and self.condition.feasible is False else "inconclusive"

    @property
    def reason(self) -> str:
        """One sentence: the corrected verdict's reason, or why no C exists (and the target)."""
        if not self.exists:
            why = str(self.correction.reason)
            if self.target is not None:
                why += f"; target M_d(q_d): {self.target.reason}"
            return why
        if self.corrected is not None:
            return self.corrected.reason
        law = "with u_C = u - C (q - q_d)"
        if self.condition is not None and self.condition.feasible is False:
            return f"{law}, condition (8) with beta_C holds for no gains ({self.condition.finsler.detail})"
        return f"{law}, condition (8) with beta_C is feasible but the LMI gave no verified gains to judge"

    def bounds_text(self, digits: int = 5) -> str:
        """``k > 695.38``-style text of the corrected bounds (empty when no C exists)."""
        from .exact import fmt_num

        if self.condition is None:
            return ""
        parts = []
        for g, b in self.condition.bounds_as_dict().items():
            parts.append(f"no {g} works" if b["lower"] is None else f"{g} > {fmt_num(float(b['lower']), digits)}")
        return ", ".join(parts)

    def hint(self) -> str | None:
        """The one extra line of a check that fails because eta is not exact, or None.

        ``"with u_C = u - C (q - q_d), (8) is sufficient: k > 695.38, linearization hurwitz"``:
        the bound of the corrected (8) and the corrected linearization at
        :attr:`gains`.  None when no C exists.  The sentence names no CLI flag
        (core messages never do): the caller appends its own pointer, e.g.
        ``" (run with --correct)"``.  Whether to print it (a fail caused by
        ``eta-not-exact``) is the caller's decision.
        """
        if not self.exists:
            return None
        law = "with u_C = u - C (q - q_d), (8) is sufficient"
        if self.condition is not None and self.condition.feasible is False:
            return f"{law}, but it holds for no gains"
        line = f"{law}: {self.bounds_text()}"
        if self.corrected is not None:
            line += f", linearization {self.corrected.linearization.verdict.value}"
        return line

    def as_dict(self) -> dict[str, Any]:
        """The ``correction`` object of ``idapbc.check/1`` (docs/method.md, "The exactness correction").

        With a C: ``{exists: true, C, C_exact, beta, skew_residual, bounds,
        linearization, verdict, reason}``; ``bounds`` has the form of check's
        top-level ``bounds``, ``linearization`` that of its top-level
        ``linearization`` (``{gains, Kv, max_real_part, eigenvalues, verdict}``)
        or null without gains.  Without: ``{exists: false, reason, asymmetry,
        target_Md}`` (``target_Md`` the verified target rows, or null).
        """
        c = self.correction
        if not self.exists:
            md = self.target.Md if self.target is not None and self.target.found else None
            return {
                "exists": False,
                "reason": self.reason,
                "asymmetry": c.asymmetry,
                "target_Md": None if md is None else [list(r) for r in md],
            }
        d = c.as_dict()
        return {
            "exists": True,
            "C": d["C"],
            "C_exact": d["C_exact"],
            "beta": d["beta"],
            "skew_residual": c.skew_residual,
            "bounds": self.condition.bounds_as_dict() if self.condition is not None else {},
            "linearization": None if self.corrected is None else self.corrected.linearization.as_dict(),
            "verdict": self.verdict,
            "reason": self.reason,
        }


def analyse(
    system: System,
    cm: ConditionMatrices,
    *,
    gains: Mapping[str, float | sp.Expr] | None = None,
    Kv: ArrayLike | None = None,
    force: bool = False,
    with_target: bool = True,
) -> CorrectionAnalysis | None:
    """The corrected design of ``system``, judged: one call for check, report and the hint line.

    docs/method.md, "The exactness correction": the file's correction (its
    ``correction:`` key) or, with ``force``, the minimum-norm C, computed
    exactly; condition (8) with ``beta_C`` judged by :func:`judge`; the
    corrected law's verdict by :func:`corrected_verdict` at the given gains or
    the probe.  The target ``M_d(q_d)`` LMI is solved only when no C exists,
    so the usual call is cheap (exact linear algebra and one 50-digit spectrum).

    Parameters
    ----------
    system
        A built system without free parameters.
    cm
        Its condition matrices at q_d.
    gains
        Gain name -> value to judge at (every gain); None: the probe (twice the bounds).
    Kv
        Damping injection; None: the file's, else identity.
    force
        Analyse the minimum-norm C even when the file has no ``correction:`` key.
    with_target
        Solve the target-M_d(q_d) LMI when no C exists (False: skip it, e.g. for the hint line).

    Returns
    -------
    CorrectionAnalysis or None
        None when the file has no ``correction:`` key and ``force`` is False.

    Raises
    ------
    UsageError
        Free parameters remain, or ``gains`` misses a gain.
    SpecError
        The file's explicit C is invalid (see :func:`correction_for`).
    """
    corr = correction_for(system, cm, force=force, with_target=with_target)
    if corr is None:
        return None
    if not corr.exists:
        return CorrectionAnalysis(corr, None, None, gains is not None, None, corr.target)
    cond = judge(cm, corr)
    if gains is not None:
        missing = [g for g in cm.gains if g not in gains]
        if missing:
            raise UsageError(f"no value for gain(s) {', '.join(missing)} to judge the corrected design at")
        judged: dict[str, float] | None = {g: float(sp.N(gains[g], 30)) for g in cm.gains}
        exact_gains: Mapping[str, float | sp.Expr] = {g: gains[g] for g in cm.gains}
    else:
        judged = cond.probe()
        exact_gains = dict(judged or {})
    verdict = None
    if judged is not None:
        from .exact import fmt_num

        probe = "the probe " + ", ".join(f"{g} = {fmt_num(v)}" for g, v in judged.items())
        at = "the given gains" if gains is not None else probe
        verdict = corrected_verdict(system, cm, corr, exact_gains, Kv, condition=cond, at=at)
    return CorrectionAnalysis(corr, cond, judged, gains is not None, verdict, None)
