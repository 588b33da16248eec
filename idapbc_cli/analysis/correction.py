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
* The corrected law is judged by check's one pipeline
  (:func:`idapbc_cli.analysis.check.check_corrected` on the condition matrices of
  :func:`idapbc_cli.analysis.condition.corrected`: beta_C, the skew part of J_C, G C in
  A_cl), as ``sweep --correct`` does; :class:`CorrectionAnalysis` carries the
  correction and that result, :func:`idapbc_cli.analysis.check.analyse` builds it, and
  :func:`corrected_linearization` is the corrected A_cl at given gains.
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

from ..base.errors import UsageError
from ..base.exact import is_exact, to_numpy
from .condition import ConditionMatrices

if TYPE_CHECKING:
    from ..model.system import System
    from .check import CheckResult
    from .closed_loop import Linearization

__all__ = [
    "BatchedCorrection",
    "Correction",
    "CorrectionSource",
    "CorrectionStatus",
    "CorrectionAnalysis",
    "TargetInertia",
    "batched_correction",
    "correct",
    "corrected_linearization",
    "correction_for",
    "existence_matrix",
    "jc_symmetric",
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


def jc_symmetric(residual: Any, J_norm: Any, P_norm: Any, C_norm: Any) -> Any:
    """Whether a float ``J_C = J + P C`` counts as symmetric: the one rule (scalars or arrays).

    ``|skew J_C|_F <= RESIDUAL_RTOL max(|J|_F, |P|_F |C|_F)`` (docs/method.md,
    "Sweeps"): used by :func:`min_norm_correction` and :func:`validate_correction`
    for inexact input, by :func:`batched_correction` and by the sweep's given C.
    Rational input is decided exactly instead (``skew J_C == 0``).
    """
    scale = np.maximum(np.maximum(J_norm, np.multiply(P_norm, C_norm)), 1e-300)
    return residual <= RESIDUAL_RTOL * scale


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
    else:
        # A float C beside exact irrational entries (sin(1)) would leave expressions that
        # mix 15-digit Floats with symbols; every later decision (cases, (15), bounds)
        # then works on the cancellation of their terms and loses the digits.  J_C is
        # a number here: evaluate it once, at 30 digits.
        JC = JC.evalf(30)
    skew = (JC - JC.T) / 2
    residual = _fro(skew)
    if exact:
        symmetric = all(e == 0 for e in skew)
    else:
        symmetric = bool(jc_symmetric(residual, _fro(cm.J), _fro(P), _fro(C)))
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
    if n > m:
        X = Jg_ @ Minv @ Md_ @ np.swapaxes(Gp, 1, 2)
        asym = np.linalg.norm((X - np.swapaxes(X, 1, 2)) / 2, axis=(1, 2))
    else:
        asym = np.zeros(N)
    beta = (JC + np.swapaxes(JC, 1, 2)) / 2
    fro = np.linalg.norm
    exists = jc_symmetric(resid, fro(J, axis=(1, 2)), fro(P, axis=(1, 2)), fro(C, axis=(1, 2)))
    return BatchedCorrection(C, JC, beta, resid, asym, exists)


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


# --------------------------------------------------------------------------- the corrected closed loop


def corrected_linearization(
    cm: ConditionMatrices,
    correction: Correction,
    gains: Mapping[str, float],
    Kv: ArrayLike | None = None,
) -> Linearization:
    """The corrected closed loop at ``(q_d, 0)`` at ``gains``, assessed at 50 digits.

    The A_cl of :func:`idapbc_cli.analysis.condition.corrected` (``G C`` in the stiffness,
    ``J2(q_d, 0)`` included) from the one builder :func:`idapbc_cli.analysis.acl.assemble`,
    decided by :func:`idapbc_cli.analysis.closed_loop.assess` (exactly when every entry is
    rational).  It is a figure, not a verdict: :func:`idapbc_cli.analysis.check.check_corrected`
    judges the corrected law.

    Parameters
    ----------
    cm
        Condition matrices at q_d (the paper's law).
    correction
        The correction (any status: a non-symmetric one is linearized as it is).
    gains
        Gain name -> value.
    Kv
        Damping injection (m x m); identity when None.

    Returns
    -------
    Linearization
    """
    from .acl import exact_closed_loop
    from .closed_loop import assess, cm_linearize
    from .condition import corrected

    m = cm.G.shape[1]
    Kv_ = np.eye(m) if Kv is None else np.asarray(Kv, dtype=float)
    cmC = corrected(cm, correction)
    A = cm_linearize(cmC, gains, Kv_)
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
    from ..base.errors import Problem, SpecError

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


# --------------------------------------------------------------------------- one result for check, report, controller and the hint


def _rational_text(text: str | None) -> sp.Rational | None:
    """``'36855/53'`` -> Rational (digits and one slash only; no parsing of expressions)."""
    import re
    from fractions import Fraction

    if text is None or not re.fullmatch(r"-?[0-9]+(/[0-9]+)?", text):
        return None
    fr = Fraction(text)
    return sp.Rational(fr.numerator, fr.denominator)


@dataclass(frozen=True)
class CorrectionAnalysis:
    """The corrected design: the correction, and the corrected law judged by check's one pipeline.

    docs/method.md, "The exactness correction" and "Verdict": ``result`` is
    :func:`idapbc_cli.analysis.check.check_corrected` (condition (8) with ``beta_C``, the
    skew part of ``J_C``, A_cl with ``G C``, :func:`idapbc_cli.analysis.verdict.decide`),
    the same pipeline as the paper's design and as ``sweep --correct``.  The
    sentences are those of :mod:`idapbc_cli.analysis.reasons`.

    Attributes
    ----------
    correction : Correction
        The correction (EXACT, or NONE_EXISTS when no C exists for this M_d).
    result : CheckResult or None
        The corrected law judged; None when no C exists.
    target : TargetInertia or None
        When no C exists: the ``M_d(q_d)`` a redesign should aim at (the LMI of
        :func:`target_inertia`); None otherwise.
    """

    correction: Correction
    result: CheckResult | None
    target: TargetInertia | None

    @property
    def exists(self) -> bool:
        """True when ``J_C`` is symmetric, so that (8) with ``beta_C`` is sufficient."""
        return self.correction.exists

    @property
    def verdict(self) -> str | None:
        """``"pass"``, ``"fail"`` or ``"inconclusive"`` for the corrected law; None when no C exists."""
        return None if self.result is None else str(self.result.verdict.value)

    @property
    def reason_code(self) -> str | None:
        """The corrected law's reason code (:class:`idapbc_cli.analysis.verdict.Reason`); None when no C exists."""
        return None if self.result is None else str(self.result.reason_code)

    @property
    def reason(self) -> str:
        """One sentence: the corrected verdict's reason, or why no C exists (and the target)."""
        from .reasons import corrected_reason

        return corrected_reason(self)

    @property
    def linearization(self) -> Linearization | None:
        """The corrected closed loop at :attr:`gains` (None when it was not run)."""
        return None if self.result is None else self.result.linearization

    @property
    def gains_given(self) -> bool:
        """True when the corrected law is judged at the caller's gains, False at its probe."""
        return self.result is not None and self.result.given_gains is not None

    @property
    def gains(self) -> dict[str, float] | None:
        """The gains the corrected law is judged at: the given ones, else the probe (None: none)."""
        if self.result is None:
            return None
        if self.result.given_gains is not None:
            return dict(self.result.given_gains)
        lin = self.result.linearization
        return None if lin is None else dict(lin.gains)

    @property
    def feasible(self) -> bool | None:
        """Whether some gains satisfy the corrected (8) (None: unknown or no C)."""
        return None if self.result is None else self.result.feasible

    def bounds_as_dict(self) -> dict[str, dict[str, Any]]:
        """Gain -> ``{lower, upper, strict, exact}`` of the corrected (8), the form of check's ``bounds``."""
        if self.result is None:
            return {}
        return {g: b.as_dict() for g, b in self.result.bounds.items()}

    def lower(self) -> dict[str, sp.Expr | float | None]:
        """Gain -> the corrected lower bound: an exact Rational where check has one, else a float."""
        out: dict[str, sp.Expr | float | None] = {}
        for g, b in (self.result.bounds if self.result is not None else {}).items():
            exact = _rational_text(b.exact)
            out[g] = None if b.lower is None else exact if exact is not None else float(b.lower)
        return out

    def bounds_text(self, digits: int = 5) -> str:
        """``k > 695.38``-style text of the corrected bounds (empty when no C exists)."""
        from .reasons import bounds_phrase

        return "" if self.result is None else bounds_phrase(self.result.bounds, digits)

    def hint(self) -> str | None:
        """The one extra line of a check that fails because eta is not exact (None when no C exists)."""
        from .reasons import hint_text

        return None if self.result is None else hint_text(self.result)

    def as_dict(self) -> dict[str, Any]:
        """The ``correction`` object of ``idapbc.check/1`` (docs/method.md, "The exactness correction").

        With a C: ``{exists: true, C, C_exact, beta, skew_residual, bounds,
        linearization, verdict, reason}``; ``bounds`` has the form of check's
        top-level ``bounds``, ``linearization`` that of its top-level
        ``linearization`` (``{gains, Kv, max_real_part, eigenvalues, verdict}``)
        or null when it was not run.  Without: ``{exists: false, reason, asymmetry,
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
        lin = self.linearization
        return {
            "exists": True,
            "C": d["C"],
            "C_exact": d["C_exact"],
            "beta": d["beta"],
            "skew_residual": c.skew_residual,
            "bounds": self.bounds_as_dict(),
            "linearization": None if lin is None else lin.as_dict(),
            "verdict": self.verdict,
            "reason": self.reason,
        }
