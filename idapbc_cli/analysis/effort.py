"""Effort: the peak input per unit of initial offset, of the linearized closed loop.

This module owns (docs/method.md, "Closed-loop figures", "Effort") the figure

    E[j, i] = max over the grid t_k in [0, T] of |(K e^{A_cl t_k} x_i)_j|,   x_i = (e_i, 0),

for each input j and coordinate i: the largest |u_j(t) - u*_j| of the linearized closed
loop ``x' = A_cl x``, ``u = u* - K x`` in ``(q - q_d, p)`` coordinates, started at a unit
offset of coordinate i with zero velocity (p = M qdot = 0).  Because the loop is linear,
an offset of size a gives a peak a E[j, i]: E is the small-offset limit of the
nonlinear peak per unit offset (per radian for an angle).

The grid: ``T = HORIZON_TIME_CONSTANTS / sigma`` (sigma = -max Re of A_cl; the
figure exists only where sigma > 0), and ``dt = min(T / MIN_STEPS, 1 / (STEPS_PER_RADIAN rho))``
with ``rho`` the spectral radius of A_cl, so the fastest mode turns by at most
1/STEPS_PER_RADIAN rad per step (the sampled peak of a sinusoid is then within
``1 - cos(1/(2 STEPS_PER_RADIAN)) < 5e-4`` of its true peak).  At most MAX_STEPS
steps are taken; a point that would need more takes ``dt = T / MAX_STEPS`` instead
(reported as ``resolved = False``).  The transition matrix ``e^{A_cl dt}`` is formed once
per point (:func:`expm`, scaling and squaring of a Taylor series in numpy, so that
check loads no scipy), its powers up to a block of BLOCK steps once, and the
response is then advanced block by block for every point and every offset at once: one
vectorized core for one design (N = 1) or a stack of them (N points of a sweep, a
population of ``tune``).  Each point is followed over its own horizon and steps, so its
figure does not depend on the other points of the stack.
Nothing depends on the machine or the clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..base.fmt import num
from ..base.reprs import short_repr

__all__ = [
    "BLOCK",
    "HORIZON_TIME_CONSTANTS",
    "MAX_STEPS",
    "MIN_STEPS",
    "STEPS_PER_RADIAN",
    "Effort",
    "closed_loop_matrix",
    "effort",
    "expm",
    "peak_input_per_offset",
]

#: The horizon in time constants 1/sigma (e^-10 of the slowest mode is left).
HORIZON_TIME_CONSTANTS = 10.0
#: Steps per radian of the fastest mode's rotation.
STEPS_PER_RADIAN = 16.0
#: Fewest steps over the horizon.
MIN_STEPS = 256
#: Most steps over the horizon (a larger need coarsens dt; ``resolved`` says so).
MAX_STEPS = 1 << 17
#: Steps advanced per vectorized block.
BLOCK = 256


#: Degree of the Taylor series of :func:`expm` (its argument is scaled to 1-norm <= 1/2).
_TAYLOR = 18


def expm(A: np.ndarray) -> np.ndarray:
    """The matrix exponential of a stack ``(N, k, k)``: scaling and squaring of a Taylor series.

    Each matrix is scaled by 2^-s_i so that its 1-norm is at most 1/2, the series is
    summed to degree 18 (the remainder is below 0.5^19/19! ~ 1.6e-23 relative), and the
    result is squared s_i times.

    Parameters
    ----------
    A : numpy.ndarray, shape (N, k, k)
        Finite matrices.

    Returns
    -------
    numpy.ndarray, shape (N, k, k)
    """
    A = np.asarray(A, dtype=float)
    k = A.shape[-1]
    norm = np.max(np.sum(np.abs(A), axis=-2), axis=-1)  # the 1-norm of each matrix
    s = np.maximum(0, np.ceil(np.log2(np.maximum(norm, 1e-300) / 0.5))).astype(int)
    X = A / (2.0 ** s)[:, None, None]
    eye = np.broadcast_to(np.eye(k), A.shape)
    E = eye.copy()
    term = eye.copy()
    for j in range(1, _TAYLOR + 1):
        term = term @ X / j
        E = E + term
    for r in range(int(s.max()) if s.size else 0):
        E = np.where((s > r)[:, None, None], E @ E, E)
    return E


def closed_loop_matrix(A_open: np.ndarray, G: np.ndarray, K_qp: np.ndarray) -> np.ndarray:
    """``A_cl = A_open - [0; G] K_qp`` on stacks: the Jacobian of plant (1) closed by the law at (q_d, 0).

    Parameters
    ----------
    A_open : numpy.ndarray, shape (N, 2n, 2n)
        :func:`idapbc_cli.analysis.performance.open_loop_matrix`.
    G : numpy.ndarray, shape (N, n, m)
        G(q_d).
    K_qp : numpy.ndarray, shape (N, m, 2n)
        The equivalent linear feedback on ``(q - q_d, p)``.

    Returns
    -------
    numpy.ndarray, shape (N, 2n, 2n)
    """
    n = G.shape[1]
    A = np.array(A_open, dtype=float, copy=True)
    A[:, n:, :] -= G @ K_qp
    return A


def peak_input_per_offset(
    A_cl: np.ndarray, K_qp: np.ndarray, *, stop_above: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The peak |u - u*| per unit initial offset of each coordinate (see the module docstring).

    Parameters
    ----------
    A_cl : numpy.ndarray, shape (N, 2n, 2n)
        The linearized closed loop in ``(q - q_d, p)``.
    K_qp : numpy.ndarray, shape (N, m, 2n)
        The equivalent linear feedback, ``u = u* - K_qp x``.
    stop_above : float, optional
        A bound on the figure (``tune --effort-max``): a point whose peak so far, largest
        over inputs and coordinates, exceeds it is followed no further, and its ``peak``
        is then the peak up to that step, a lower bound of its figure that already breaks
        the bound.  Points that hold the bound get the full figure, the same as without it.

    Returns
    -------
    peak : numpy.ndarray, shape (N, m, n)
        ``E[j, i]``; NaN where sigma <= 0 (no finite peak over t >= 0 is promised),
        where A_cl is not finite, or where the response leaves float64's range.
    horizon : numpy.ndarray, shape (N,)
        T in seconds (NaN where there is no figure).
    dt : numpy.ndarray, shape (N,)
        The grid step in seconds (NaN where there is no figure).
    resolved : numpy.ndarray of bool, shape (N,)
        False where MAX_STEPS made dt coarser than ``1 / (STEPS_PER_RADIAN rho)``.
    """
    A_cl = np.asarray(A_cl, dtype=float)
    K_qp = np.asarray(K_qp, dtype=float)
    N, n2, _ = A_cl.shape
    n = n2 // 2
    m = K_qp.shape[1]
    peak = np.full((N, m, n), np.nan)
    horizon = np.full(N, np.nan)
    dt = np.full(N, np.nan)
    resolved = np.zeros(N, dtype=bool)
    finite = np.all(np.isfinite(A_cl.reshape(N, -1)), axis=1) & np.all(np.isfinite(K_qp.reshape(N, -1)), axis=1)
    ev = np.full((N, n2), np.nan, dtype=complex)
    if finite.any():
        ev[finite] = np.linalg.eigvals(A_cl[finite])
    sigma = -np.max(ev.real, axis=1)
    rho = np.max(np.abs(ev), axis=1)
    ok = finite & (sigma > 0)
    if not ok.any():
        return peak, horizon, dt, resolved
    idx = np.flatnonzero(ok)
    T = HORIZON_TIME_CONSTANTS / sigma[idx]
    need = np.maximum(MIN_STEPS, np.ceil(T * STEPS_PER_RADIAN * rho[idx]))
    steps = np.minimum(need, MAX_STEPS).astype(np.int64)
    h = T / steps
    with np.errstate(over="ignore", invalid="ignore"):  # a response beyond float64 is no figure (NaN), not a warning
        best = _peaks(A_cl[idx], K_qp[idx], h, steps, n, stop_above)
    best[~np.all(np.isfinite(best.reshape(idx.size, -1)), axis=1)] = np.nan
    peak[idx] = best
    horizon[idx] = h * steps
    dt[idx] = h
    resolved[idx] = need <= MAX_STEPS
    return peak, horizon, dt, resolved


def _peaks(
    A: np.ndarray, K_qp: np.ndarray, h: np.ndarray, steps: np.ndarray, n: int, stop_above: float | None = None
) -> np.ndarray:
    """max over the steps 0..steps_i of |K_qp Phi^s x_i| with Phi = exp(A h): (k, m, n).

    Each point is followed over its own step count (a point's figure does not depend on
    the other points of the stack, so a tune population or a sweep gives each design
    the figure check gives it alone); points whose steps are done leave the stack, and
    so do those whose peak so far exceeds ``stop_above``.
    """
    n2 = 2 * n
    m = K_qp.shape[1]
    S = int(np.max(steps))
    Phi = expm(A * h[:, None, None])  # (k, 2n, 2n)
    B = min(BLOCK, S)
    k = A.shape[0]
    powers = np.empty((k, B, n2, n2))
    powers[:, 0] = np.eye(n2)
    for b in range(1, B):
        powers[:, b] = Phi @ powers[:, b - 1]
    jump = Phi @ powers[:, B - 1]  # Phi^B
    X = np.zeros((k, n2, n))
    X[:, :n, :] = np.eye(n)  # the columns are the starts x_i = (e_i, 0)
    KP = K_qp[:, None] @ powers  # (k, B, m, 2n): u at the steps of a block, per unit start state
    best = np.zeros((k, m, n))
    act = np.arange(k)  # the points still being followed
    block = np.arange(B)
    done = 0
    while done <= S:
        live = steps[act] >= done
        if stop_above is not None:
            live &= ~(best[act].reshape(act.size, -1).max(axis=1) > stop_above)
        if not live.all():  # drop the points whose steps are done
            act, KP, X, jump = act[live], KP[live], X[live], jump[live]
        if act.size == 0:
            break
        U = np.abs(KP @ X[:, None])  # (a, B, m, n)
        count = np.minimum(B, steps[act] + 1 - done)  # steps of this block inside each point's horizon
        U = np.where((block[None, :] < count[:, None])[:, :, None, None], U, 0.0)
        best[act] = np.maximum(best[act], U.max(axis=1))
        done += B
        X = jump @ X
    return best


@dataclass(frozen=True)
class Effort:
    """The peak input per unit offset of one design (:func:`peak_input_per_offset` at N = 1).

    Attributes
    ----------
    peak : tuple of tuple of float
        m x n: ``peak[j][i]`` is the peak |u_j - u*_j| per unit offset of coordinate i.
    horizon : float
        Seconds the response was followed (at least 10 time constants).
    dt : float
        The grid step in seconds.
    resolved : bool
        False where the step cap coarsened the grid (the peak may be underestimated).
    coordinates : tuple of str
        The coordinate names (columns of ``peak``).
    coordinate_units : tuple of (str or None)
        The unit of each coordinate from the file's ``units:`` (None: not stated).
    input_units : tuple of str or None
        The unit of each input (rows of ``peak``), None when the file states none.
    """

    peak: tuple[tuple[float, ...], ...]
    horizon: float
    dt: float
    resolved: bool
    coordinates: tuple[str, ...] = ()
    coordinate_units: tuple[str | None, ...] = ()
    input_units: tuple[str, ...] | None = None

    def __repr__(self) -> str:
        """``Effort(max=532.1, horizon=..., resolved=True)``, at most 200 characters."""
        return short_repr("Effort", [("max", self.largest), ("horizon", self.horizon), ("resolved", self.resolved)])

    @property
    def largest(self) -> float:
        """The largest entry of :attr:`peak`."""
        return float(np.max(np.array(self.peak)))

    def per_coordinate(self) -> tuple[float, ...]:
        """The largest input over the inputs, per coordinate (the inf-norm of u - u*)."""
        return tuple(float(x) for x in np.max(np.array(self.peak), axis=0))

    def phrases(self) -> list[str]:
        """One phrase per coordinate: ``574.2 per rad of q1`` (one input) or ``[9.621, 0] per unit of q1``.

        Four significant digits; the input's unit follows the number when the file
        states it and there is one input; "unit" stands for a coordinate unit not stated.
        The one wording of ``check``'s effort line and the controller's header.
        """
        out = []
        m = len(self.peak)
        for i, name in enumerate(self.coordinates):
            col = [self.peak[j][i] for j in range(m)]
            unit = self.coordinate_units[i] if i < len(self.coordinate_units) else None
            if m == 1:
                value = num(col[0], 4) + (f" {self.input_units[0]}" if self.input_units else "")
            else:
                value = "[" + ", ".join(num(x, 4) for x in col) + "]"
            out.append(f"{value} per {unit or 'unit'} of {name}")
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON form ``{peak_u_per_offset, coordinates, coordinate_units, input_units, horizon, dt, resolved}``."""
        return {
            "peak_u_per_offset": [[x if math.isfinite(x) else None for x in r] for r in self.peak],
            "coordinates": list(self.coordinates),
            "coordinate_units": list(self.coordinate_units),
            "input_units": None if self.input_units is None else list(self.input_units),
            "horizon": self.horizon,
            "dt": self.dt,
            "resolved": self.resolved,
        }


def effort(A_cl: np.ndarray, K_qp: np.ndarray) -> Effort | None:
    """:func:`peak_input_per_offset` for one design; None where there is no figure (sigma <= 0, or not finite).

    Parameters
    ----------
    A_cl : numpy.ndarray, shape (2n, 2n)
    K_qp : numpy.ndarray, shape (m, 2n)
    """
    peak, T, h, res = peak_input_per_offset(np.asarray(A_cl, float)[None], np.asarray(K_qp, float)[None])
    if not math.isfinite(float(T[0])) or not np.all(np.isfinite(peak[0])):
        return None
    return Effort(tuple(tuple(float(x) for x in r) for r in peak[0]), float(T[0]), float(h[0]), bool(res[0]))
