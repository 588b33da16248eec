"""Numeric analysis of the linearized closed loop at the desired equilibrium.

This module owns everything that works on *numbers* at ``q_d`` once the model
has been evaluated there (see docs/method.md, "Linearized closed loop" and "When
Theorem 1 does not hold"):

* :func:`linearize` checks the inputs and builds the ``2n x 2n`` matrix ``A_cl``
  of the closed loop (10) at ``(q_d, 0)`` with :func:`idapbc_cli.analysis.acl.assemble`
  (the one builder, also of the sweep's stacks and of the exact matrix);
  :func:`cm_linearize` does it from condition matrices;
* :func:`assess` decides the signs of its eigenvalues with ``mpmath`` at 50
  digits and returns a :class:`Linearization` with a :class:`Stability`
  verdict;
* :func:`scan_hurwitz` scans one gain on a logarithmic grid and returns the
  gain intervals where ``A_cl`` is Hurwitz (:class:`ScanResult`);
* :func:`eta_jacobian` and :func:`eta_skew` give the matrix ``J`` whose skew
  part ``S = (J - J^T)/2`` makes condition (8) insufficient.

Inputs are numpy float arrays already evaluated at ``q_d``; nothing here
depends on the rest of the package except :mod:`idapbc_cli.base.errors`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any

import mpmath
import numpy as np

from idapbc_cli.base.errors import IdapbcError, InternalError, UsageError

from ..base.deadline import step
from ..base.reprs import short_repr

if TYPE_CHECKING:  # numpy.typing is not needed at run time (annotations are strings)
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]

__all__ = [
    "ClosedLoopError",
    "Interval",
    "Linearization",
    "ScanResult",
    "Stability",
    "assess",
    "cm_linearize",
    "eta_jacobian",
    "exact_stability",
    "eta_skew",
    "linearize",
    "scan_hurwitz",
]

#: Working precision (decimal digits) of the eigenvalue sign decision.
MP_DIGITS = 50
#: A real part with ``|Re| <= ZERO_RTOL * max(1, ||A_cl||_F)`` counts as zero.
ZERO_RTOL = 1e-25
#: In :func:`scan_hurwitz`, a float64 maximal real part within
#: ``FLOAT_AMBIGUOUS_RTOL * max(1, ||A_cl||_F)`` of zero is re-decided with mpmath.
FLOAT_AMBIGUOUS_RTOL = math.sqrt(np.finfo(float).eps)


class ClosedLoopError(IdapbcError):
    """The closed loop cannot be formed at ``q_d`` (singular matrix, non-finite entry).

    ``matrix`` names the matrix at fault (``"M"``, ``"Md"``, ``"G_perp"``, ``"Jg"``, ...), so
    that a caller holding the system file can point at the key it comes from.
    """

    def __init__(self, message: str, position: object = None, matrix: str = "") -> None:
        super().__init__(message, position)  # type: ignore[arg-type]
        self.matrix = matrix


class Stability(Enum):
    """Spectral verdict on the linearized closed loop."""

    HURWITZ = "hurwitz"
    """Every eigenvalue has a negative real part: locally exponentially stable."""
    MARGINAL = "marginal"
    """No eigenvalue in the open right half plane, at least one on the imaginary axis."""
    UNSTABLE = "unstable"
    """Some eigenvalue has a positive real part: q_d is unstable."""


@dataclass(frozen=True)
class Linearization:
    """The spectrum of ``A_cl`` for one choice of gains, with its verdict.

    Attributes
    ----------
    gains : dict
        Gain name -> value used to build ``A_cl``.
    Kv : list of list of float
        The damping injection matrix ``Kv`` (m x m).
    max_real_part : float
        Largest real part of the eigenvalues, computed at 50 digits and rounded
        to float.  A value with ``|Re| <= 1e-25 max(1, ||A_cl||_F)`` counts as zero.
    eigenvalues : tuple of complex
        All eigenvalues, sorted by real part descending (ties: imaginary part
        descending).
    verdict : Stability
        HURWITZ, MARGINAL or UNSTABLE, decided from the 50-digit computation
        or, when ``exact``, from the exact characteristic polynomial.
    exact : bool
        Whether the verdict was decided exactly (rational ``A_cl``).
    """

    gains: dict[str, float]
    Kv: list[list[float]]
    max_real_part: float
    eigenvalues: tuple[complex, ...]
    verdict: Stability
    exact: bool = False
    zero_tol: float = 0.0
    #: Its figures, the equivalent linear feedback and the usability warnings
    #: (:class:`idapbc_cli.performance.Performance`; set by check, None elsewhere).
    performance: Any = None
    #: The undamped modes of a marginal linearization, named
    #: (:class:`idapbc_cli.analysis.modes.MarginalMode`; set by check, empty elsewhere).
    modes: tuple[Any, ...] = ()

    def __repr__(self) -> str:
        """``Linearization(verdict=unstable, max_re=0.0846, eigenvalues=4, gains={k: 3000}, ...)``, at most 200 characters."""
        return short_repr("Linearization", [
            ("verdict", self.verdict), ("max_re", self.max_real_part), ("eigenvalues", len(self.eigenvalues)),
            ("exact", self.exact), ("gains", self.gains),
        ])

    def shown(self, x: float) -> float:
        """``x`` for display: 0 when ``|x| <= zero_tol`` (it counts as zero; JSON keeps ``x``)."""
        return 0.0 if abs(x) <= self.zero_tol else x

    def zero_note(self, fmt: Callable[[float], str] = lambda t: f"{t:.2g}") -> str:
        """`` (|Re| <= 1e-25)`` when the largest real part is nonzero noise inside the zero band."""
        x = self.max_real_part
        if x == 0 or abs(x) > self.zero_tol:
            return ""
        return f" (|Re| <= {fmt(self.zero_tol)})"

    def as_dict(self) -> dict[str, Any]:
        """JSON form: ``{gains, Kv, max_real_part, eigenvalues: [[re, im], ...], verdict, figures}``, and ``marginal_modes`` when there are any."""
        out = {
            "gains": dict(self.gains),
            "Kv": [list(row) for row in self.Kv],
            "max_real_part": self.max_real_part,
            "eigenvalues": [[z.real, z.imag] for z in self.eigenvalues],
            "verdict": self.verdict.value,
            "figures": None if self.performance is None else self.performance.as_dict(),
        }
        if self.modes:  # a marginal linearization's named modes (docs/method.md, "Marginal modes")
            out["marginal_modes"] = [mode.as_dict() for mode in self.modes]
        return out


@dataclass(frozen=True)
class Interval:
    """One gain interval on which ``A_cl`` is Hurwitz.

    Attributes
    ----------
    lo, hi : float
        Endpoints.  An endpoint inside the scan range is a refined sign change
        of the maximal real part (relative accuracy ``rtol``); an endpoint on
        the scan boundary only says the interval extends at least that far.
    lo_at_bound, hi_at_bound : bool
        Whether ``lo`` (``hi``) is the boundary of the scanned range.
    midpoint : float
        Geometric midpoint ``sqrt(lo * hi)`` where the verdict was confirmed.
    midpoint_verdict : Stability
        The 50-digit verdict at ``midpoint``.
    """

    lo: float
    hi: float
    lo_at_bound: bool
    hi_at_bound: bool
    midpoint: float
    midpoint_verdict: Stability

    def __repr__(self) -> str:
        """``Interval(lo=..., hi=..., midpoint_verdict=hurwitz, ...)``, at most 200 characters."""
        return short_repr("Interval", [
            ("lo", self.lo), ("hi", self.hi), ("midpoint_verdict", self.midpoint_verdict),
            ("lo_at_bound", self.lo_at_bound), ("hi_at_bound", self.hi_at_bound),
        ])

    @property
    def confirmed(self) -> bool:
        """True when the 50-digit verdict at the midpoint is HURWITZ."""
        return self.midpoint_verdict is Stability.HURWITZ

    def describe(self) -> str:
        """Render as ``(lo, hi)``, with ``[``/``]`` on a side that reaches the scan boundary."""
        left = "[" if self.lo_at_bound else "("
        right = "]" if self.hi_at_bound else ")"
        return f"{left}{_fmt(self.lo)}, {_fmt(self.hi)}{right}"

    def as_dict(self) -> dict[str, Any]:
        """JSON form of the interval."""
        return {
            "lo": self.lo,
            "hi": self.hi,
            "lo_at_bound": self.lo_at_bound,
            "hi_at_bound": self.hi_at_bound,
            "midpoint": self.midpoint,
            "midpoint_verdict": self.midpoint_verdict.value,
        }


@dataclass(frozen=True)
class ScanResult:
    """Result of :func:`scan_hurwitz` for one gain.

    Attributes
    ----------
    intervals : tuple of Interval
        Hurwitz intervals confirmed at 50 digits at their midpoints, ascending.
    k_range : tuple of float
        The scanned range ``(k_lo, k_hi)``.
    points : int
        Number of grid points.
    gain : str
        Name of the scanned gain (used in :meth:`describe`).
    unconfirmed : tuple of Interval
        Candidate intervals whose midpoint verdict was not HURWITZ.  Normally
        empty; non-empty means the float64 screening was misled.
    """

    intervals: tuple[Interval, ...]
    k_range: tuple[float, float]
    points: int
    gain: str = "k"
    unconfirmed: tuple[Interval, ...] = ()

    def __repr__(self) -> str:
        """``ScanResult(gain='k', result='hurwitz for k in (...)', points=...)``, at most 200 characters."""
        return short_repr("ScanResult", [("gain", self.gain), ("result", self.describe()), ("points", self.points)])

    def describe(self) -> str:
        """One line of English, e.g. ``hurwitz for k in (12.3, 456.7)``."""
        lo, hi = self.k_range
        if not self.intervals:
            text = f"none found in [{_fmt(lo)}, {_fmt(hi)}]"
        else:
            parts = " and ".join(iv.describe() for iv in self.intervals)
            text = f"hurwitz for {self.gain} in {parts}"
            bounds = [
                _fmt(b)
                for iv in self.intervals
                for b, at in ((iv.lo, iv.lo_at_bound), (iv.hi, iv.hi_at_bound))
                if at
            ]
            if bounds:
                text += f" (reaches the scan boundary at {', '.join(bounds)})"
        if self.unconfirmed:
            text += f"; {len(self.unconfirmed)} candidate interval(s) not confirmed"
        return text

    def as_dict(self) -> dict[str, Any]:
        """JSON form: ``{gain, k_range, points, intervals, unconfirmed, description}``."""
        return {
            "gain": self.gain,
            "k_range": [self.k_range[0], self.k_range[1]],
            "points": self.points,
            "intervals": [iv.as_dict() for iv in self.intervals],
            "unconfirmed": [iv.as_dict() for iv in self.unconfirmed],
            "description": self.describe(),
        }


# --------------------------------------------------------------------------- helpers


def _fmt(x: float) -> str:
    """Six significant digits, with compact exponents (``1e6`` rather than ``1e+06``)."""
    from ..base.fmt import fmt_compact

    return fmt_compact(x)


def _matrix(name: str, a: ArrayLike, rows: int | None, cols: int | None) -> FloatArray:
    """Convert to a 2-D float array and check its shape (``None`` = any)."""
    arr = np.asarray(a, dtype=float)
    if arr.size == 0 and cols is not None:
        arr = arr.reshape(0 if rows is None else rows, cols)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {arr.shape}")
    if (rows is not None and arr.shape[0] != rows) or (cols is not None and arr.shape[1] != cols):
        raise ValueError(f"{name} has shape {arr.shape}, expected ({rows}, {cols})")
    if not np.all(np.isfinite(arr)):
        raise ClosedLoopError(
            f"{name} has an entry at q_d that is not a finite double-precision number", matrix=name
        )
    return arr


def _solve(name: str, a: FloatArray, b: FloatArray) -> FloatArray:
    """``a^-1 b``, reporting a singular ``a`` as a :class:`ClosedLoopError`."""
    if a.shape[0] == 0:
        return np.zeros((0, b.shape[1]))
    try:
        x = np.linalg.solve(a, b)
    except np.linalg.LinAlgError as exc:
        raise ClosedLoopError(f"{name} is singular at q_d", matrix=name) from exc
    cond = np.linalg.cond(a)
    if not np.isfinite(cond) or cond * np.finfo(float).eps >= 1.0:
        raise ClosedLoopError(
            f"{name} at q_d has condition number {cond:.3g}, beyond what the double-precision"
            " linearization resolves; rescale the coordinates or the parameters",
            matrix=name,
        )
    return np.asarray(x, dtype=float)


def _unmatched_jacobian(Gperp: FloatArray, Jg: FloatArray, n: int) -> FloatArray:
    """``D = Gperp^T (Gperp Gperp^T)^-1 Jg`` (zero when ``n - m = 0``)."""
    if Gperp.shape[0] == 0:
        return np.zeros((n, n))
    return Gperp.T @ _solve("G_perp G_perp^T", Gperp @ Gperp.T, Jg)


# --------------------------------------------------------------------------- linearization


def linearize(
    M: ArrayLike,
    Md: ArrayLike,
    G: ArrayLike,
    Gperp: ArrayLike,
    Jg: ArrayLike,
    H: ArrayLike,
    Kv: ArrayLike,
    *,
    J2: ArrayLike | None = None,
    C: ArrayLike | None = None,
) -> FloatArray:
    """Build the linearization of the closed loop (10) at ``(q_d, 0)``.

    ``A_cl = [[0, M^-1], [-(Md M^-1 H + D + G C), (P_G J2_0 - G Kv G^T) Md^-1]]`` with
    ``D = Gperp^T (Gperp Gperp^T)^-1 Jg`` and ``P_G = G (G^T G)^-1 G^T``
    (docs/method.md, "Linearized closed loop"), built by :func:`idapbc_cli.analysis.acl.assemble`
    after the inputs are checked.  ``J2_0 = J2(q_d, p = 0)``: a J2 linear in p drops
    out, a constant one does not.  ``C`` is the exactness correction
    ``u_C = u - C (q - q_d)`` (docs/method.md, "The exactness correction").

    Parameters
    ----------
    M, Md : array_like, shape (n, n)
        Inertia and desired inertia at ``q_d``.
    G : array_like, shape (n, m)
        Input matrix at ``q_d``.
    Gperp : array_like, shape (n - m, n)
        Left annihilator of ``G`` at ``q_d``; may have zero rows (fully actuated).
    Jg : array_like, shape (n - m, n)
        ``d(Gperp grad V)/dq`` at ``q_d``.
    H : array_like, shape (n, n)
        ``sum_i k_i alpha_i``, the Hessian of ``V_dh`` at ``q_d``.
    Kv : array_like, shape (m, m)
        Damping injection gain.
    J2 : array_like, shape (n, n), optional
        ``J2(q_d, p = 0)``; None (the default) when it is zero.
    C : array_like, shape (m, n), optional
        Constant gain of the exactness correction ``c(q) = C (q - q_d)``;
        None (the default) is the uncorrected law.

    Returns
    -------
    numpy.ndarray, shape (2n, 2n)
        ``A_cl`` acting on ``(dq, dp)``.

    Raises
    ------
    ClosedLoopError
        If ``M``, ``Md`` or ``Gperp Gperp^T`` is singular, or an entry is not finite.
    ValueError
        If the shapes do not fit together (a programming error).
    """
    step("linearization")
    from .acl import closed_loop_matrix

    M_ = _matrix("M", M, None, None)
    n = M_.shape[0]
    M_ = _matrix("M", M_, n, n)
    Md_ = _matrix("Md", Md, n, n)
    G_ = _matrix("G", G, n, None)
    m = G_.shape[1]
    Gp = _matrix("G_perp", Gperp, n - m, n)
    Jg_ = _matrix("Jg", Jg, n - m, n)
    H_ = _matrix("H", H, n, n)
    Kv_ = _matrix("Kv", Kv, m, m)
    J2_ = None if J2 is None else _matrix("J2", J2, n, n)
    C_ = None if C is None else _matrix("C", C, m, n)
    # Refuse what the builder cannot invert (singular or beyond double precision).
    eye = np.eye(n)
    _solve("M", M_, eye)
    _solve("Md", Md_, eye)
    if Gp.shape[0]:
        _solve("G_perp G_perp^T", Gp @ Gp.T, Jg_)
    if J2_ is not None:
        _solve("G^T G", G_.T @ G_, G_.T @ J2_)
    one = [X[None] for X in (M_, Md_, G_, Gp, Jg_, H_, Kv_)]
    return closed_loop_matrix(
        *one, J2=None if J2_ is None else J2_[None], C=None if C_ is None else C_[None]
    )[0]


def eta_jacobian(M: ArrayLike, Md: ArrayLike, Gperp: ArrayLike, Jg: ArrayLike) -> FloatArray:
    """``J = M Md^-1 Gperp^T (Gperp Gperp^T)^-1 Jg`` at ``q_d``.

    ``beta = (J + J^T)/2`` is the second term of condition (8); ``J`` is the
    Jacobian of ``grad eta = M Md^-1 d`` at ``q_d``.

    Parameters
    ----------
    M, Md : array_like, shape (n, n)
        Inertia and desired inertia at ``q_d``.
    Gperp : array_like, shape (n - m, n)
        Left annihilator of ``G`` at ``q_d`` (may have zero rows).
    Jg : array_like, shape (n - m, n)
        ``d(Gperp grad V)/dq`` at ``q_d``.

    Returns
    -------
    numpy.ndarray, shape (n, n)
        The matrix ``J``.
    """
    M_ = _matrix("M", M, None, None)
    n = M_.shape[0]
    M_ = _matrix("M", M_, n, n)
    Md_ = _matrix("Md", Md, n, n)
    Gp = _matrix("G_perp", Gperp, None, n)
    Jg_ = _matrix("Jg", Jg, Gp.shape[0], n)
    D = _unmatched_jacobian(Gp, Jg_, n)
    return M_ @ _solve("Md", Md_, D)


def eta_skew(J: ArrayLike) -> float:
    """Frobenius norm of the skew part ``S = (J - J^T)/2``.

    When it is not zero, ``grad eta`` is not a gradient and condition (8) is
    not sufficient for stability (docs/method.md, "When Theorem 1 does not hold").

    Parameters
    ----------
    J : array_like, shape (n, n)
        Usually :func:`eta_jacobian`.

    Returns
    -------
    float
        ``||(J - J^T)/2||_F``.
    """
    J_ = _matrix("J", J, None, None)
    return float(np.linalg.norm((J_ - J_.T) / 2.0, "fro"))


# --------------------------------------------------------------------------- spectrum



def exact_closed_loop(cm: Any, gains: Mapping[str, Any], Kv: Any) -> Any:
    """A_cl of ``cm`` in sympy numbers, or None; see :func:`idapbc_cli.analysis.acl.exact_closed_loop`."""
    from .acl import exact_closed_loop as build

    return build(cm, gains, Kv)


def cm_linearize(cm: Any, gains: Mapping[str, float], Kv: ArrayLike) -> FloatArray:
    """The float A_cl of condition matrices ``cm`` (the paper's law, or the corrected one).

    :func:`linearize` with ``H = sum_i k_i alpha_i`` at ``gains``, ``cm.J2`` and ``cm.C``.
    """
    from ..base.exact import to_numpy

    n = cm.M.shape[0]
    H = np.zeros((n, n))
    for g in cm.gains:
        H = H + float(gains[g]) * to_numpy(cm.alpha[g])
    return linearize(
        to_numpy(cm.M), to_numpy(cm.Md), to_numpy(cm.G), to_numpy(cm.G_perp), to_numpy(cm.Jg), H, Kv,
        J2=None if cm.J2 is None else to_numpy(cm.J2), C=None if cm.C is None else to_numpy(cm.C),
    )


def _scale(A: FloatArray) -> float:
    """``max(1, ||A||_F)``, without overflow when entries are near 1e154 or larger."""
    peak = float(np.max(np.abs(A))) if A.size else 0.0
    if not peak > 0 or not math.isfinite(peak):
        return max(1.0, peak) if peak == peak else 1.0
    return max(1.0, peak * float(np.linalg.norm(A / peak, "fro")))


def _real_in_band(ev: Sequence[Any], tol: Any) -> list[Any]:
    """The eigenvalues with an imaginary part inside the zero band ``tol`` made real.

    A real A_cl has real eigenvalues or conjugate pairs; the solver's imaginary
    rounding of a real one (``-1.612 + 1.9e-50i``) is not a property of A_cl.
    """
    return [mpmath.mpc(mpmath.re(z), 0) if abs(mpmath.im(z)) <= tol else z for z in ev]


def _mp_spectrum(A: FloatArray, entries: Sequence[Sequence[Any]] | None = None) -> tuple[list[Any], Stability]:
    """Eigenvalues of ``A`` at 50 digits (real part descending) and their verdict.

    ``entries`` (mpmath numbers at 50 digits or more) replace the float entries:
    the spectrum of the exact matrix rather than of its float rounding.
    """
    tol = ZERO_RTOL * _scale(A)
    with mpmath.workdps(MP_DIGITS):
        if entries is None:
            # float -> mpf is exact, so this is the spectrum of the float matrix itself.
            Amp = mpmath.matrix([[mpmath.mpf(float(x)) for x in row] for row in A.tolist()])
        else:
            Amp = mpmath.matrix([[mpmath.mpf(x) for x in row] for row in entries])
        mtol = mpmath.mpf(tol)
        ev = _real_in_band(mpmath.eig(Amp, left=False, right=False), mtol)
        ev = sorted(ev, key=lambda z: (mpmath.re(z), mpmath.im(z)), reverse=True)
        verdict = _stability_of(ev, mtol)
    return list(ev), verdict


def _stability_of(ev: Sequence[Any], tol: Any) -> Stability:
    """Unstable if a real part is above ``tol``, marginal if one is within it, else hurwitz."""
    res = [mpmath.re(z) for z in ev]
    if any(r > tol for r in res):
        return Stability.UNSTABLE
    if any(abs(r) <= tol for r in res):
        return Stability.MARGINAL
    return Stability.HURWITZ


def _hurwitz_minors(coeffs: Sequence[Any]) -> bool:
    """Exact Hurwitz test of a monic polynomial ``s^N + a1 s^(N-1) + ... + aN``.

    All roots lie in the open left half-plane iff every leading minor of the
    Hurwitz matrix is positive (Routh-Hurwitz; docs/method.md, "Linearized closed loop").
    """
    import sympy as sp

    a = list(coeffs)
    N = len(a) - 1
    if N == 0:
        return True
    H = sp.zeros(N, N)
    for i in range(N):
        for j in range(N):
            idx = 2 * j - i + 1
            if 0 <= idx <= N:
                H[i, j] = a[idx]
    return all(H[:r, :r].det(method="bareiss") > 0 for r in range(1, N + 1))


def exact_stability(A: Any) -> Stability:
    """The spectral verdict of a rational matrix, decided exactly (no tolerance).

    The characteristic polynomial ``p`` (Berkowitz, exact rationals) is Hurwitz iff
    its Hurwitz minors are positive.  Otherwise the roots on the imaginary axis
    are the ``s = i w`` with ``w`` a real common root of ``Re p(iw)`` and
    ``Im p(iw)``: a non-real common root means a pair of roots mirrored across
    the axis (one in the right half-plane); without one, ``p`` divided by the
    axis factor must be Hurwitz for MARGINAL, else UNSTABLE (docs/method.md,
    "Linearized closed loop").

    Parameters
    ----------
    A : sympy.Matrix
        Square, every entry rational.
    """
    import sympy as sp

    s, w = sp.Symbol("s"), sp.Symbol("w", real=True)
    p = sp.Poly(A.charpoly(s, simplify=lambda e: e).as_expr(), s, domain="QQ")
    p = p.monic()
    if _hurwitz_minors(p.all_coeffs()):
        return Stability.HURWITZ
    piw = sp.expand(p.as_expr().subs(s, sp.I * w))
    R = sp.Poly(sp.re(piw), w, domain="QQ")
    Im = sp.Poly(sp.im(piw), w, domain="QQ")
    g = sp.gcd(R, Im)
    if g.degree() <= 0:
        return Stability.UNSTABLE  # not Hurwitz and nothing on the axis
    if g.sqf_part().count_roots() != g.sqf_part().degree():
        return Stability.UNSTABLE  # a non-real common root: a root in the right half-plane
    axis = sp.Poly(sp.expand(g.as_expr().subs(w, -sp.I * s)), s)
    axis = sp.Poly(sp.expand(axis.as_expr() / axis.LC()), s, domain="QQ")
    q, r = sp.div(p, axis)
    if not r.is_zero:
        raise InternalError(f"the axis factor {axis.as_expr()} does not divide {p.as_expr()}")
    return Stability.MARGINAL if _hurwitz_minors(q.monic().all_coeffs()) else Stability.UNSTABLE


def assess(
    A_cl: ArrayLike,
    gains: Mapping[str, float],
    Kv: ArrayLike | Sequence[Sequence[float]],
    *,
    exact: Any = None,
) -> Linearization:
    """Eigenvalues of ``A_cl`` and the spectral verdict, decided at 50 digits.

    The float matrix is converted exactly to ``mpmath`` numbers and its
    eigenvalues are computed with ``mpmath.eig`` at 50 significant digits.  A
    real part with ``|Re| <= 1e-25 * max(1, ||A_cl||_F)`` counts as zero.  The
    extra precision resolves the rounding of the eigen-solver, not of the
    input: structural zeros of the float matrix stay exact.

    Parameters
    ----------
    A_cl : array_like, shape (2n, 2n)
        Usually :func:`linearize`.
    gains : mapping of str to float
        The gains used to build ``A_cl`` (recorded in the result).
    Kv : array_like, shape (m, m)
        The damping gain used (recorded in the result).

    Returns
    -------
    Linearization
        Eigenvalues sorted by real part descending, and the verdict.

    exact : sympy.Matrix, optional
        ``A_cl`` as a sympy matrix of numbers (no free symbols), of which
        ``A_cl`` is the float rounding.  Its entries evaluated at 60 digits
        replace the float ones in the 50-digit computation; when every entry
        is rational, the verdict is decided exactly (:func:`exact_stability`,
        when ``exact`` is within the size bounds of
        :func:`idapbc_cli.base.exact.exact_algebra_ok`, else the 50-digit verdict
        stands) and must agree with the 50-digit one wherever that one is
        outside the zero band.

    Raises
    ------
    ClosedLoopError
        If ``A_cl`` has a non-finite entry.
    InternalError
        If the exact and the 50-digit verdicts contradict each other.
    """
    step("linearization: eigenvalues")
    A = _matrix("A_cl", A_cl, None, None)
    if A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ValueError(f"A_cl must be a non-empty square matrix, got shape {A.shape}")
    decided_exactly = False
    if exact is None:
        ev, verdict = _mp_spectrum(A)
    else:
        entries = [[str(exact[i, j].evalf(MP_DIGITS + 10)) for j in range(exact.shape[1])] for i in range(exact.shape[0])]
        ev, verdict = _mp_spectrum(A, entries)
        if all(getattr(e, "is_Rational", False) for e in exact):
            from ..base.exact import exact_algebra_ok

            exact_verdict = exact_stability(exact) if exact_algebra_ok(exact.shape[0], [exact]) else None
            if exact_verdict is not None:
                if verdict is not Stability.MARGINAL and exact_verdict is not verdict:
                    raise InternalError(
                        f"A_cl is exactly {exact_verdict.value} but {verdict.value} at {MP_DIGITS} digits"
                    )
                # 50-digit MARGINAL means |Re| <= 1e-25 |A|: the exact decision refines it.
                verdict, decided_exactly = exact_verdict, True
    zero_tol = ZERO_RTOL * _scale(A)
    resolved = _resolved_spectrum(A, exact)
    if resolved is not None:
        # A badly scaled A_cl: the 50-digit eigenvalues below 1e-50 ||A_cl|| were rounding;
        # these are the eigenvalues of A_cl itself (docs/method.md, "Linearized closed loop").
        ev, res_verdict, zero_tol = resolved
        if not decided_exactly:
            verdict = res_verdict
    with mpmath.workdps(MP_DIGITS):
        # Exactly marginal: the largest real part is exactly 0 (roots on the axis, none right of it).
        max_re = 0.0 if decided_exactly and verdict is Stability.MARGINAL else float(mpmath.re(ev[0]))
        # Sorted after rounding, so that a conjugate pair lists +Im first.
        eigenvalues = tuple(
            sorted((complex(z) for z in ev), key=lambda z: (z.real, z.imag), reverse=True)
        )
    Kv_arr = np.atleast_2d(np.asarray(Kv, dtype=float))
    return Linearization(
        gains={str(name): float(v) for name, v in gains.items()},
        Kv=[[float(x) for x in row] for row in Kv_arr.tolist()],
        max_real_part=max_re,
        eigenvalues=eigenvalues,
        verdict=verdict,
        exact=decided_exactly,
        zero_tol=zero_tol,
    )


#: Largest ||A_cl||_F whose 50-digit eigenvalues are printed as they are: their rounding
#: (about 1e-50 ||A_cl||) then stays below 1e-40, far inside the zero band of a unit matrix.
RESOLVED_SCALE = 1e10
#: Most digits spent to resolve a badly scaled A_cl.
MAX_RESOLVE_DIGITS = 600


def _resolved_spectrum(A: FloatArray, exact: Any) -> tuple[list[Any], Stability, float] | None:
    """The eigenvalues of a badly scaled ``A_cl`` at enough digits to resolve every one.

    At :data:`MP_DIGITS` digits an eigenvalue is only known to about
    ``1e-50 ||A_cl||``; with ``||A_cl|| = 2e180`` that is 1e130, and eigenvalues such as
    -1 and -0.375 +- 1.22e90 i come out as 0.  With ``MP_DIGITS + log10 ||A_cl||`` digits
    the rounding is about 1e-50 in absolute terms, as for a matrix of norm 1, and the zero
    band becomes ``ZERO_RTOL`` absolute.  None when ``||A_cl|| <= RESOLVED_SCALE`` (nothing
    to resolve) or more than :data:`MAX_RESOLVE_DIGITS` digits would be needed.

    Returns
    -------
    (eigenvalues, verdict, zero band) or None
    """
    scale = _scale(A)
    if not scale > RESOLVED_SCALE:
        return None
    dps = MP_DIGITS + math.ceil(math.log10(scale)) + 10
    if dps > MAX_RESOLVE_DIGITS:
        return None
    with mpmath.workdps(dps):
        if exact is None:
            Amp = mpmath.matrix([[mpmath.mpf(float(x)) for x in row] for row in A.tolist()])
        else:
            Amp = mpmath.matrix(
                [[mpmath.mpf(str(exact[i, j].evalf(dps + 10))) for j in range(exact.shape[1])] for i in range(exact.shape[0])]
            )
        tol = mpmath.mpf(ZERO_RTOL)
        ev = _real_in_band(mpmath.eig(Amp, left=False, right=False), tol)
        ev = sorted(ev, key=lambda z: (mpmath.re(z), mpmath.im(z)), reverse=True)
        verdict = _stability_of(ev, tol)
    return list(ev), verdict, ZERO_RTOL


def _float_max_real(A: FloatArray) -> float:
    return float(np.max(np.linalg.eigvals(A).real))


def _hurwitz(A: FloatArray) -> bool:
    """Whether ``A`` is Hurwitz: float64 when clear-cut, otherwise the 50-digit verdict."""
    A = _matrix("A_cl", A, None, None)
    m = _float_max_real(A)
    band = FLOAT_AMBIGUOUS_RTOL * _scale(A)
    if m > band:
        return False
    if m < -band:
        return True
    return _mp_spectrum(A)[1] is Stability.HURWITZ


def _bisect(
    pred: Callable[[float], bool], a: float, b: float, rtol: float, max_iter: int = 200
) -> float:
    """Refine a change of ``pred`` between ``a`` and ``b`` (``pred(a) != pred(b)``).

    Bisects geometrically (the gains are positive and scanned on a log grid)
    until ``|b - a| <= rtol * min(a, b)``; returns the end on the Hurwitz side.
    """
    pa = pred(a)
    for _ in range(max_iter):
        if abs(b - a) <= rtol * min(a, b):
            break
        c = math.sqrt(a * b)
        if not a < c < b and not b < c < a:
            break
        if pred(c) == pa:
            a = c
        else:
            b = c
    return a if pa else b


def scan_hurwitz(
    build: Callable[[float], ArrayLike],
    k_lo: float,
    k_hi: float,
    *,
    points: int = 60,
    gain: str = "k",
    Kv: ArrayLike | None = None,
    rtol: float = 1e-9,
) -> ScanResult:
    """Find the intervals of one gain ``k`` on which ``A_cl(k)`` is Hurwitz.

    The maximal real part is evaluated with float64 numpy on ``points``
    log-spaced gains in ``[k_lo, k_hi]``; a value within
    ``sqrt(eps) * max(1, ||A_cl||_F)`` of zero is re-decided at 50 digits.
    Each change of sign between grid points is refined by bisection to
    relative accuracy ``rtol``, and each candidate interval is confirmed by
    :func:`assess` at its geometric midpoint.  Intervals narrower than the
    grid spacing can be missed.

    Parameters
    ----------
    build : callable
        ``build(k)`` returns ``A_cl`` for gain ``k`` (other gains held fixed).
    k_lo, k_hi : float
        Scan range, ``0 < k_lo < k_hi``.
    points : int, optional
        Number of grid points (at least 2).
    gain : str, optional
        Name of the gain, used in the description and the midpoint records.
    Kv : array_like, optional
        Damping gain, recorded in the midpoint assessments (default ``[[1]]``).
    rtol : float, optional
        Relative accuracy of interior interval endpoints.

    Returns
    -------
    ScanResult
        Confirmed Hurwitz intervals in ascending order.

    Raises
    ------
    UsageError
        If the range or the number of points is invalid.
    """
    step("linearization: gain scan")
    if not (math.isfinite(k_lo) and math.isfinite(k_hi)) or not 0.0 < k_lo < k_hi:
        raise UsageError(f"scan range must satisfy 0 < k_lo < k_hi, got [{k_lo}, {k_hi}]")
    if points < 2:
        raise UsageError(f"a scan needs at least 2 points, got {points}")
    if not 0.0 < rtol < 1.0:
        raise UsageError(f"rtol must be in (0, 1), got {rtol}")
    k_lo, k_hi = float(k_lo), float(k_hi)
    Kv_rec: ArrayLike = [[1.0]] if Kv is None else Kv

    def pred(k: float) -> bool:
        return _hurwitz(np.asarray(build(k), dtype=float))

    grid = np.geomspace(k_lo, k_hi, points)
    grid[0], grid[-1] = k_lo, k_hi
    flags = [pred(float(k)) for k in grid]

    confirmed: list[Interval] = []
    rejected: list[Interval] = []
    i = 0
    while i < points:
        if not flags[i]:
            i += 1
            continue
        j = i
        while j + 1 < points and flags[j + 1]:
            j += 1
        lo_at, hi_at = i == 0, j == points - 1
        lo = k_lo if lo_at else _bisect(pred, float(grid[i]), float(grid[i - 1]), rtol)
        hi = k_hi if hi_at else _bisect(pred, float(grid[j]), float(grid[j + 1]), rtol)
        mid = math.sqrt(lo * hi)
        verdict = assess(np.asarray(build(mid), dtype=float), {gain: mid}, Kv_rec).verdict
        iv = Interval(lo, hi, lo_at, hi_at, mid, verdict)
        (confirmed if iv.confirmed else rejected).append(iv)
        i = j + 1
    return ScanResult(
        intervals=tuple(confirmed),
        k_range=(float(k_lo), float(k_hi)),
        points=points,
        gain=gain,
        unconfirmed=tuple(rejected),
    )
