"""How usable a linearized closed loop is: its figures, the equivalent linear feedback, two warnings.

This module owns (docs/method.md, "Closed-loop figures"):

* the **equivalent linear feedback** K at ``(q_d, 0)``: ``u ~ u* - K (x - x_d)``,
  from the linearization of the law (3) (minus ``C (q - q_d)`` when corrected).
  With ``P_G^+ = (G^T G)^-1 G^T`` and ``H = sum_i k_i alpha_i``,

  ``K_q = P_G^+ (M_d M^-1 H - P) + C``,   ``K_p = (Kv G^T - P_G^+ J2_0) M_d^-1``,

  where ``P = Hess V - d(G(q) u*)/dq`` is the **plant stiffness** at q_d
  (``u* = P_G^+ grad V`` the equilibrium input) and ``J2_0 = J2(q_d, p = 0)``.
  The term ``-(dP_G^+/dq_j) grad V`` of ``du/dq`` equals ``P_G^+ (dG/dq_j) u*``
  because ``grad V = G u*`` at an assignable q_d.  In ``(q, qdot)``
  coordinates ``p = M(q) qdot``, and at ``qdot = 0`` the q-derivative of
  ``M(q) qdot`` vanishes, so ``K_qqdot = [K_q, K_p M(q_d)]``;
* the **open loop** at q_d, ``A_open = [[0, M^-1], [-P, 0]]``, ``B = [0; G]``,
  with ``A_cl = A_open - B K`` (the matching conditions make the two agree);
* the **plant's time scale** ``T = 1 / rho(A_open)`` (``rho`` the spectral
  radius).  A plant without one (``rho = 0``: no potential, or a chain of
  integrators such as the VTOL's) takes the closed loop's own ``1 / rho(A_cl)``;
* the **effort**, the peak |u - u*| per unit initial offset of each coordinate of the
  linearized loop ``A_cl = A_open - B K`` (:mod:`idapbc_cli.analysis.effort`);
* two **warnings** on a hurwitz linearization that is not a usable design:
  ``slow-decay`` when the time constant ``1 / sigma`` exceeds
  ``slow_factor * T`` (default 100), and ``low-damping`` when ``zeta_min`` is
  below ``min_damping`` (default 0.05).  They leave the verdict alone.

The figures themselves (sigma, time constant, settling, zeta_min) are
:func:`idapbc_cli.figures.spectral_figures`'s; everything here works on stacks
``(N, ., .)`` so that check (N = 1) and the sweep share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import sympy as sp

from ..base.errors import UsageError
from ..base.reprs import short_repr
from .effort import Effort, closed_loop_matrix, effort
from .figures import spectral_figures

__all__ = [
    "DEFAULT_MIN_DAMPING",
    "DEFAULT_SLOW_FACTOR",
    "LinearFeedback",
    "Performance",
    "Thresholds",
    "feedback_matrix",
    "fmt_duration",
    "linear_law",
    "open_loop_matrix",
    "performance",
    "plant_stiffness",
    "qqdot_feedback",
    "time_scale",
    "warning_flags",
]

#: ``slow-decay``: the time constant is above this many plant time scales.
DEFAULT_SLOW_FACTOR = 100.0
#: ``low-damping``: the smallest damping ratio is below this.
DEFAULT_MIN_DAMPING = 0.05
#: Spectral radius of ``M^-1 P`` (squared open-loop frequencies) counted as zero, relative.
_ZERO_REL = 1e-12


@dataclass(frozen=True)
class Thresholds:
    """Where a hurwitz design earns ``slow-decay`` or ``low-damping``.

    Attributes
    ----------
    slow_factor
        ``slow-decay`` when ``1/sigma > slow_factor * T_plant``.
    min_damping
        ``low-damping`` when ``zeta_min < min_damping``.
    """

    slow_factor: float = DEFAULT_SLOW_FACTOR
    min_damping: float = DEFAULT_MIN_DAMPING

    def validated(self, slow_label: str = "--slow-decay-factor", damping_label: str = "--min-damping") -> Thresholds:
        """``self``, or a :class:`~idapbc_cli.errors.UsageError` naming the option at fault."""
        f, z = self.slow_factor, self.min_damping
        if isinstance(f, bool) or not isinstance(f, int | float) or not math.isfinite(f) or not f > 0:
            raise UsageError(f"{slow_label}: expected a finite number > 0, found {f!r}")
        if isinstance(z, bool) or not isinstance(z, int | float) or not 0 <= z <= 1:
            raise UsageError(f"{damping_label}: expected a number between 0 and 1, found {z!r}")
        return Thresholds(float(f), float(z))

    def as_dict(self) -> dict[str, float]:
        """JSON form ``{slow_decay_factor, min_damping}``."""
        return {"slow_decay_factor": self.slow_factor, "min_damping": self.min_damping}


# --------------------------------------------------------------------------- the plant


def plant_stiffness(system: Any) -> sp.Matrix:
    """``P = Hess V - d(G(q) u*)/dq`` at q_d, with ``u* = (G^T G)^-1 G^T grad V`` (grounded, exact).

    Parameters
    ----------
    system
        A built system; swept parameters may stay free symbols.

    Returns
    -------
    sympy.Matrix, n x n
        The open loop linearizes to ``dp' = -P dq + G du`` at ``(q_d, 0)``
        (``grad_q`` of the kinetic energy is quadratic in p and drops out).
    """
    s = system
    q = list(s.q)
    hess = sp.Matrix(s.ground(sp.hessian(s.V, q)))
    G0 = sp.Matrix(s.ground(s.G))
    grad = sp.Matrix(s.ground(sp.Matrix([sp.diff(s.V, x) for x in q])))
    GtG = G0.T * G0
    u_star = (GtG.inv() if not any(e.free_symbols for e in GtG) else GtG.adjugate() / GtG.det()) * G0.T * grad
    cols = [sp.Matrix(s.ground(s.G.diff(x))) * u_star for x in q]
    dGu = sp.Matrix.hstack(*cols) if cols else sp.zeros(s.n, s.n)
    return sp.Matrix(hess - dGu)


def _inv(X: np.ndarray) -> np.ndarray:
    return np.linalg.solve(X, np.broadcast_to(np.eye(X.shape[-1]), X.shape))


def open_loop_matrix(M: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``A_open = [[0, M^-1], [-P, 0]]`` on stacks ``(N, n, n)``; the input matrix is ``[0; G]``."""
    N, n, _ = M.shape
    A = np.zeros((N, 2 * n, 2 * n))
    A[:, :n, n:] = _inv(M)
    A[:, n:, :n] = -P
    return A


def feedback_matrix(
    M: np.ndarray,
    Md: np.ndarray,
    G: np.ndarray,
    H: np.ndarray,
    P: np.ndarray,
    Kv: np.ndarray,
    *,
    J2: np.ndarray | None = None,
    C: np.ndarray | None = None,
) -> np.ndarray:
    """The equivalent linear feedback ``K`` in ``(q, p)`` coordinates: ``u ~ u* - K (x - x_d)``.

    Parameters
    ----------
    M, Md, H, P : numpy.ndarray, shape (N, n, n)
        Inertia, desired inertia, ``sum_i k_i alpha_i`` and the plant stiffness
        (:func:`plant_stiffness`) at q_d.
    G : numpy.ndarray, shape (N, n, m)
    Kv : numpy.ndarray, shape (N, m, m)
    J2 : numpy.ndarray, shape (N, n, n), optional
        ``J2(q_d, p = 0)``; None where it is zero.
    C : numpy.ndarray, shape (N, m, n), optional
        The exactness correction.

    Returns
    -------
    numpy.ndarray, shape (N, m, 2n)
        ``[K_q, K_p]`` (see the module docstring).
    """
    Gt = np.swapaxes(G, -1, -2)
    Pplus = np.linalg.solve(Gt @ G, Gt)
    Mdinv = _inv(Md)
    Kq = Pplus @ (Md @ np.linalg.solve(M, H) - P)
    if C is not None:
        Kq = Kq + C
    inner = Kv @ Gt
    if J2 is not None:
        inner = inner - Pplus @ J2
    Kp = inner @ Mdinv
    return np.concatenate([Kq, Kp], axis=-1)


def qqdot_feedback(K_qp: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``K`` in ``(q, qdot)`` coordinates: ``[K_q, K_p M(q_d)]`` (``p = M(q) qdot``, at ``qdot = 0``)."""
    n = M.shape[-1]
    return np.concatenate([K_qp[..., :n], K_qp[..., n:] @ M], axis=-1)


def time_scale(M: np.ndarray, P: np.ndarray, closed_loop_ev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plant's time scale ``1 / rho(A_open)`` per point, and where it came from.

    ``A_open``'s eigenvalues are ``+-sqrt(mu)`` for the eigenvalues ``mu`` of
    ``-M^-1 P``, so ``rho(A_open) = sqrt(rho(M^-1 P))`` (no 2n x 2n eigenproblem,
    and no sqrt(eps) noise of a defective one).  Where ``rho(M^-1 P)`` is zero
    (relative to ``|M^-1 P|_F``, or all of it is zero) the closed loop's own
    ``1 / rho(A_cl)`` is used.

    Returns
    -------
    T : numpy.ndarray, shape (N,)
        Seconds (``inf`` where neither loop has a nonzero eigenvalue).
    open_loop : numpy.ndarray of bool, shape (N,)
        True where T is the open loop's.
    """
    X = np.linalg.solve(M, P)
    rho2 = np.max(np.abs(np.linalg.eigvals(X)), axis=1)
    scale = np.linalg.norm(X.reshape(X.shape[0], -1), axis=1)
    open_ok = rho2 > _ZERO_REL * np.maximum(scale, 1e-300)
    rho_cl = np.max(np.abs(np.atleast_2d(closed_loop_ev)), axis=1)
    with np.errstate(divide="ignore"):
        T = np.where(open_ok, 1.0 / np.sqrt(np.where(open_ok, rho2, 1.0)), 1.0 / rho_cl)
    return T, open_ok


def warning_flags(
    sigma: np.ndarray, zeta_min: np.ndarray, T_plant: np.ndarray, thresholds: Thresholds
) -> tuple[np.ndarray, np.ndarray]:
    """``(slow_decay, low_damping)`` per point; both False where the loop is not hurwitz (sigma <= 0)."""
    sigma = np.asarray(sigma, float)
    hurwitz = sigma > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        slow = hurwitz & (1.0 / np.where(hurwitz, sigma, 1.0) > thresholds.slow_factor * np.asarray(T_plant, float))
    low = hurwitz & (np.asarray(zeta_min, float) < thresholds.min_damping)
    return slow, low


# --------------------------------------------------------------------------- one design


def fmt_duration(seconds: float) -> str:
    """A duration for people: ``0.25 s``, ``41 s``, ``12 min``, ``8.2 h``, ``3.1 d`` (3 significant digits).

    >>> fmt_duration(29700.0), fmt_duration(10.21), fmt_duration(float("inf"))
    ('8.25 h', '10.2 s', 'inf')
    """
    if not math.isfinite(seconds):
        return "inf"
    for unit, size, limit in (("s", 1.0, 120.0), ("min", 60.0, 7200.0), ("h", 3600.0, 172800.0)):
        if abs(seconds) < limit:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds / 86400.0:.3g} d"


@dataclass(frozen=True)
class LinearFeedback:
    """The equivalent linear feedback at ``(q_d, 0)``: ``u ~ u* - K (x - x_d)``.

    Attributes
    ----------
    K_qp
        m x 2n, acting on ``(q - q_d, p)``.
    K_qqdot
        m x 2n, acting on ``(q - q_d, qdot)``: ``[K_q, K_p M(q_d)]``.
    u_star
        The equilibrium input ``u(q_d, 0)``.
    """

    K_qp: tuple[tuple[float, ...], ...]
    K_qqdot: tuple[tuple[float, ...], ...]
    u_star: tuple[float, ...]

    def __repr__(self) -> str:
        return short_repr("LinearFeedback", [("norm", self.norm), ("m", len(self.K_qqdot))])

    @property
    def norm(self) -> float:
        """``|K|``: the largest singular value of ``K_qqdot`` (the Euclidean norm of the row when m = 1)."""
        return float(np.linalg.norm(np.array(self.K_qqdot), 2))

    def as_dict(self) -> dict[str, Any]:
        """JSON form ``{K_qp, K_qqdot, norm, u_star}`` (an entry beyond a double, of an ill-scaled model, as null)."""
        return {
            "K_qp": [[_finite(x) for x in r] for r in self.K_qp],
            "K_qqdot": [[_finite(x) for x in r] for r in self.K_qqdot],
            "norm": _finite(self.norm),
            "u_star": [_finite(x) for x in self.u_star],
        }


def _finite(x: float) -> float | None:
    """``x``, or None (JSON null) where it is not a finite number."""
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class Performance:
    """The figures of one linearization (see the module docstring).

    Attributes
    ----------
    sigma, time_constant, settling, zeta_min, omega_at_zeta_min
        :func:`idapbc_cli.figures.spectral_figures` (``inf`` time constant and
        settling where sigma <= 0).
    plant_time_scale
        Seconds; ``time_scale_source`` says whether it is the open loop's
        (``open-loop``) or, for a plant without one, the closed loop's (``closed-loop``).
    open_loop_eigenvalues
        Of ``A_open``.
    feedback
        The equivalent linear feedback.
    slow_decay, low_damping
        The two warnings.
    thresholds
        The thresholds they were judged with.
    effort
        The peak |u - u*| per unit offset of each coordinate
        (:class:`idapbc_cli.analysis.effort.Effort`); None where sigma <= 0.
    """

    sigma: float
    time_constant: float
    settling: float
    zeta_min: float
    omega_at_zeta_min: float
    plant_time_scale: float
    time_scale_source: str
    open_loop_eigenvalues: tuple[complex, ...]
    feedback: LinearFeedback
    slow_decay: bool
    low_damping: bool
    thresholds: Thresholds = field(default_factory=Thresholds)
    effort: Effort | None = None

    def __repr__(self) -> str:
        return short_repr("Performance", [
            ("sigma", self.sigma), ("zeta_min", self.zeta_min), ("K_norm", self.feedback.norm),
            ("warnings", ", ".join(self.warning_codes) or None),
        ])

    @property
    def warning_codes(self) -> tuple[str, ...]:
        """``slow-decay`` and/or ``low-damping``, in this order."""
        return tuple(c for c, on in (("slow-decay", self.slow_decay), ("low-damping", self.low_damping)) if on)

    def warning_message(self, code: str) -> str:
        """The sentence of a warning of :attr:`warning_codes`."""
        if code == "slow-decay":
            src = "its fastest open-loop eigenvalue" if self.time_scale_source == "open-loop" else (
                "the closed loop's fastest mode (the open loop has no nonzero eigenvalue)"
            )
            return (
                f"the time constant 1/sigma = {fmt_duration(self.time_constant)} is more than"
                f" {self.thresholds.slow_factor:g} times the plant's time scale"
                f" {fmt_duration(self.plant_time_scale)} (1/|lambda| of {src}):"
                " the design converges, but too slowly to be used"
            )
        return (
            f"the smallest damping ratio zeta_min = {self.zeta_min:.3g} (mode at"
            f" {self.omega_at_zeta_min:.4g} rad/s) is below {self.thresholds.min_damping:g}:"
            " the design converges, but rings"
        )

    def caveat(self) -> str:
        """``""``, or ``", but time constant 8.2 h"`` / ``", but zeta_min 0.03"`` for the summary line."""
        parts = []
        if self.slow_decay:
            parts.append(f"time constant {fmt_duration(self.time_constant)}")
        if self.low_damping:
            parts.append(f"zeta_min {self.zeta_min:.2g}")
        return (", but " + " and ".join(parts)) if parts else ""

    def as_dict(self) -> dict[str, Any]:
        """JSON form (infinite durations as null)."""
        return {
            "sigma": self.sigma,
            "time_constant": _finite(self.time_constant),
            "settling_2pct": _finite(self.settling),
            "zeta_min": _finite(self.zeta_min),
            "omega_at_zeta_min": _finite(self.omega_at_zeta_min),
            "plant_time_scale": _finite(self.plant_time_scale),
            "time_scale_source": self.time_scale_source,
            "open_loop_eigenvalues": [[z.real, z.imag] for z in self.open_loop_eigenvalues],
            "K": self.feedback.as_dict(),
            "warnings": list(self.warning_codes),
            "thresholds": self.thresholds.as_dict(),
            "effort": None if self.effort is None else self.effort.as_dict(),
        }


def _float(Mx: Any) -> np.ndarray:
    return np.array(sp.Matrix(Mx).evalf(30).tolist(), dtype=float)


def _linear_law(system: Any, cm: Any, gains: Any, Kv: np.ndarray) -> tuple[np.ndarray, ...]:
    """M, G, P, K_qp, K_qqdot, A_open (stacks of one) and u* of the law at (q_d, 0)."""
    M, Md, G = (_float(X)[None] for X in (cm.M, cm.Md, cm.G))
    n = M.shape[1]
    H = np.zeros((1, n, n))
    for g in cm.gains:
        H = H + float(gains[g]) * _float(cm.alpha[g])[None]
    P = _float(plant_stiffness(system))[None]
    J2 = None if cm.J2 is None else _float(cm.J2)[None]
    C = None if cm.C is None else _float(cm.C)[None]
    Kv_ = np.asarray(Kv, float).reshape(1, G.shape[2], G.shape[2])
    K_qp = feedback_matrix(M, Md, G, H, P, Kv_, J2=J2, C=C)
    K_qqdot = qqdot_feedback(K_qp, M)
    A_open = open_loop_matrix(M, P)
    Gt = G[0].T
    u_star = np.linalg.solve(Gt @ G[0], Gt @ _float(system.ground(sp.Matrix([sp.diff(system.V, x) for x in system.q]))).reshape(-1))
    return M, G, P, K_qp, K_qqdot, A_open, u_star


def _named_effort(system: Any, A_cl: np.ndarray, K_qp: np.ndarray) -> Effort | None:
    """:func:`idapbc_cli.analysis.effort.effort` with the coordinates' names and the file's units."""
    eff = effort(A_cl[0], K_qp[0])
    if eff is None:
        return None
    names = tuple(str(x) for x in system.q)
    units = getattr(getattr(system, "spec", None), "units", None)
    return replace(
        eff,
        coordinates=names,
        coordinate_units=tuple(None if units is None else units.coordinate(x) for x in names),
        input_units=None if units is None else units.inputs,
    )


def linear_law(system: Any, cm: Any, gains: Any, Kv: np.ndarray) -> tuple[LinearFeedback, Effort | None]:
    """The equivalent linear feedback and the effort of the law at ``gains`` (``controller``'s header).

    The same assembly as :func:`performance` (which check prints), without the spectrum.

    Parameters
    ----------
    system
        The built system (numeric).
    cm
        Its condition matrices: the paper's law, or the corrected one
        (:func:`idapbc_cli.analysis.condition.corrected`).
    gains
        Gain name -> float.
    Kv
        (m, m) damping gain.

    Returns
    -------
    (LinearFeedback, Effort or None)
        The effort is None where the linearized loop does not decay (sigma <= 0).

    Raises
    ------
    numpy.linalg.LinAlgError
        Where G^T G (or M, M_d) is singular at q_d.
    """
    _, G, _, K_qp, K_qqdot, A_open, u_star = _linear_law(system, cm, gains, Kv)
    fb = LinearFeedback(
        tuple(tuple(float(x) for x in r) for r in K_qp[0]),
        tuple(tuple(float(x) for x in r) for r in K_qqdot[0]),
        tuple(float(x) for x in u_star),
    )
    return fb, _named_effort(system, closed_loop_matrix(A_open, G, K_qp), K_qp)


def performance(
    system: Any,
    cm: Any,
    gains: Any,
    Kv: np.ndarray,
    eigenvalues: Any,
    max_re: float,
    thresholds: Thresholds | None = None,
) -> Performance:
    """The figures of one linearization (check's N = 1 use of the stack functions).

    Parameters
    ----------
    system
        The built system (numeric).
    cm
        Its :class:`~idapbc_cli.condition.ConditionMatrices` (the paper's law or the corrected one).
    gains
        Gain name -> float, where the linearization was taken.
    Kv
        (m, m) damping gain.
    eigenvalues, max_re
        The linearization's spectrum and (50-digit) largest real part.
    thresholds
        The warnings' thresholds (defaults when None).
    """
    th = thresholds or Thresholds()
    M, G, P, K_qp, K_qqdot, A_open, u_star = _linear_law(system, cm, gains, Kv)
    ev = np.array([list(eigenvalues)], dtype=complex)
    fig = spectral_figures(ev, max_re=np.array([max_re]))
    T, open_ok = time_scale(M, P, ev)
    slow, low = warning_flags(fig.sigma, fig.zeta_min, T, th)
    eff = _named_effort(system, closed_loop_matrix(A_open, G, K_qp), K_qp) if fig.sigma[0] > 0 else None
    ev_open = np.linalg.eigvals(A_open)[0]
    ev_open = ev_open[np.lexsort((-ev_open.imag, -ev_open.real))]
    return Performance(
        sigma=float(fig.sigma[0]),
        time_constant=float(fig.time_constant[0]),
        settling=float(fig.settling[0]),
        zeta_min=float(fig.zeta_min[0]),
        omega_at_zeta_min=float(fig.omega_at_zeta_min[0]),
        plant_time_scale=float(T[0]),
        time_scale_source="open-loop" if bool(open_ok[0]) else "closed-loop",
        open_loop_eigenvalues=tuple(complex(z) for z in ev_open),
        feedback=LinearFeedback(
            tuple(tuple(float(x) for x in r) for r in K_qp[0]),
            tuple(tuple(float(x) for x in r) for r in K_qqdot[0]),
            tuple(float(x) for x in u_star),
        ),
        slow_decay=bool(slow[0]),
        low_damping=bool(low[0]),
        thresholds=th,
        effort=eff,
    )
