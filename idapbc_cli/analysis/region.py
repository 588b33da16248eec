"""``idapbc region``: where the nonlinear closed loop converges, from a grid of starts.

This module owns the region map (docs/method.md, "Region of attraction"):

* every start of a grid of initial coordinates (the others at q_d, momenta
  ``p0``) is integrated at once: one explicit Dormand-Prince 5(4) integrator over
  an ``(N, 2n)`` stack of states, with a step size and an error control per row
  (:func:`integrate_starts`); a row that is classified is frozen, the others go on
  with the rows still running only.  The law is the one compiled field of
  :mod:`idapbc_cli.analysis.simulate` (:meth:`ClosedLoopField.evaluate_batch`),
  evaluated on the whole stack per stage;
* each start is **converged** (``|x - x_d| < tol`` before the horizon, with the
  time it first got there), **diverged** (the state or the law stopped being
  finite, the coordinates left ``|q - q_d|_inf <= bound`` (a full turn by default) or the
  momenta ``|p|_inf <= 1e6``, the law's value left ``|u|_inf <= 1e9``, the step size
  collapsed, or, once a domain is plugged in, the state left the law's domain),
  or **not settled** (neither by the horizon);
* the default horizon is a few time constants of the linearization
  (:func:`idapbc_cli.analysis.figures.spectral_figures`), capped;
* a sampled Lyapunov estimate: ``V = x~^T P x~`` with ``A_cl^T P + P A_cl = -I``,
  and the largest level ``c`` such that ``dV/dt < 0`` at every one of a fixed-seed
  sample of points of ``{V <= c}`` (:func:`lyapunov_estimate`).  It is a sampled
  estimate, not a proof.

Nothing here depends on the wall clock or on the machine: step sizes come from the
error control alone and the sample from a fixed seed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any, Protocol

import numpy as np

from ..base.deadline import step
from ..base.errors import UsageError
from .domain import LawDomain
from .figures import spectral_figures
from .simulate import ClosedLoopField

__all__ = [
    "Divergence",
    "Domain",
    "LyapunovEstimate",
    "Outcome",
    "RegionResult",
    "StartsResult",
    "default_horizon",
    "horizon_of",
    "integrate_starts",
    "lyapunov_estimate",
    "region_map",
]

FloatArray = np.ndarray

#: The default horizon is this many time constants 1/sigma of the linearization ...
HORIZON_TIME_CONSTANTS = 10.0
#: ... and at most this many seconds (also the horizon when the linearization does not decay).
HORIZON_CAP = 300.0
#: A start has converged when ``|x - x_d|_2 < TOL`` (q and p together).
TOL = 1e-3
#: A start whose coordinates leave ``|q - q_d|_inf <= BOUND`` (a full turn) has diverged ...
BOUND = 2 * math.pi
#: ... and so has one whose momenta leave ``|p|_inf <= P_BOUND`` (simulate's blow-up bound).
P_BOUND = 1e6
#: Integrator tolerances (per component: ``atol + rtol |x|``).
RTOL = 1e-6
ATOL = 1e-8
#: Steps per start before it counts as stalled (the step size collapsed).
MAX_STEPS = 20_000
#: A start whose law value leaves ``|u|_inf <= U_BOUND`` has diverged (the law is singular nearby).
U_BOUND = 1e9
#: A step below ``H_MIN_REL * max(1, horizon)`` counts as a collapsed step size.
H_MIN_REL = 1e-12
#: Points of the Lyapunov sample and its seed.
LYAPUNOV_SAMPLES = 100_000
LYAPUNOV_SEED = 20261221
#: Rounds of the Lyapunov level search before it gives up.
LYAPUNOV_ROUNDS = 40


class Outcome(Enum):
    """What became of one start."""

    CONVERGED = "converged"
    DIVERGED = "diverged"
    NOT_SETTLED = "not settled"


class Divergence(Enum):
    """Why a start counts as diverged."""

    NON_FINITE = "non-finite"
    BOUND = "bound"
    LAW = "law"
    STALLED = "stalled"
    DOMAIN = "domain"

    @property
    def describe(self) -> str:
        """A sentence for the text output."""
        return {
            "non-finite": "the state or the law's value stopped being finite",
            "bound": "the state left the bound on |q - q_d|_inf or on |p|_inf",
            "law": "the law's value left |u|_inf <= 1e9 (the law is singular nearby)",
            "stalled": "the step size collapsed (the law is singular nearby, or the state escapes in finite time)",
            "domain": "the state left the law's domain",
        }[self.value]


class Domain(Protocol):
    """Where the law is defined: a plug-in of the classification (e.g. a box around q_d).

    ``inside(Q)`` takes coordinates (N x n) and returns a boolean array (N,);
    a start whose accepted state leaves it is diverged (:attr:`Divergence.DOMAIN`).
    """

    @property
    def description(self) -> str:
        """The domain in one line (named by the text and JSON)."""
        ...

    def inside(self, Q: FloatArray) -> FloatArray:
        """True where the law is defined."""
        ...


# ---------------------------------------------------------------------------
# Dormand-Prince 5(4), one step size per row
# ---------------------------------------------------------------------------

_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_A = [
    [],
    [1 / 5],
    [3 / 40, 9 / 40],
    [44 / 45, -56 / 15, 32 / 9],
    [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729],
    [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
]
_B = np.array([35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84, 0.0])
#: b5 - b4 (the error estimate is ``h sum_s E_s k_s``).
_E = np.array([-71 / 57600, 0.0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
#: The 4th-order continuous extension of Dormand-Prince (Shampine 1986):
#: ``x(t + theta h) = x + h sum_s k_s sum_j P[s, j] theta^(j+1)``.
_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799],
    [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072],
    [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632],
    [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
    [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
])  # fmt: skip


@dataclass(frozen=True)
class StartsResult:
    """The integration of a stack of starts (arrays of shape (N,) unless said).

    Attributes
    ----------
    outcome : numpy.ndarray of int
        0 converged, 1 diverged, 2 not settled (the order of :class:`Outcome`).
    divergence : numpy.ndarray of int
        The index of the :class:`Divergence` of a diverged row, -1 elsewhere.
    t_converge : numpy.ndarray
        The first time ``|x - x_d| = tol`` (from the continuous extension), NaN where not converged.
    t_end : numpy.ndarray
        The time where the row was classified (the horizon for not settled).
    peak_u : numpy.ndarray
        The largest ``|u_j|`` at the accepted steps up to ``t_end`` (the finite values).
    steps, rejected : numpy.ndarray of int
        Accepted and rejected steps of each row.
    evaluations : int
        Rows times stages evaluated in all (the cost).
    """

    outcome: FloatArray
    divergence: FloatArray
    t_converge: FloatArray
    t_end: FloatArray
    peak_u: FloatArray
    steps: FloatArray
    rejected: FloatArray
    evaluations: int


def _rms(a: FloatArray) -> FloatArray:
    return np.sqrt(np.mean(a * a, axis=1))


def integrate_starts(
    field: ClosedLoopField,
    X0: FloatArray,
    horizon: float,
    *,
    tol: float = TOL,
    bound: float = BOUND,
    domain: Domain | None = None,
    rtol: float = RTOL,
    atol: float = ATOL,
    max_steps: int = MAX_STEPS,
) -> StartsResult:
    """Integrate the closed loop from every row of ``X0`` (N x 2n) and classify each start.

    Parameters
    ----------
    field
        The compiled closed loop (with its correction and saturation).
    X0
        The starts, one state ``(q, p)`` per row.
    horizon
        The end time; a row that has not converged by then is not settled.
    tol, bound
        Converged: ``|x - x_d|_2 < tol``; diverged: ``|q - q_d|_inf > bound`` or
        ``|p|_inf >`` :data:`P_BOUND`.
    domain
        Where the law is defined (None: no such test).
    rtol, atol
        The error control of each row (RMS norm of the local error over
        ``atol + rtol max(|x_old|, |x_new|)``, as ``scipy.integrate.RK45``).
    max_steps
        Accepted steps per row before it counts as stalled.

    Returns
    -------
    StartsResult
    """
    X = np.array(X0, dtype=float, copy=True)
    N, d = X.shape
    n = field.n
    xd = np.concatenate([np.asarray(field.qd, dtype=float), np.zeros(n)])

    def rhs(Y: FloatArray) -> tuple[FloatArray, FloatArray]:
        F, U, _ = field.evaluate_batch(Y)
        return F, U

    outcome = np.full(N, -1, dtype=int)
    divergence = np.full(N, -1, dtype=int)
    t = np.zeros(N)
    t_conv = np.full(N, np.nan)
    t_end = np.zeros(N)
    steps = np.zeros(N, dtype=int)
    rejected = np.zeros(N, dtype=int)
    evaluations = 2 * N
    F, U = rhs(X)
    with np.errstate(all="ignore"):
        peak = np.where(np.all(np.isfinite(U), axis=1), np.max(np.abs(U), axis=1, initial=0.0), 0.0)
        h_min = H_MIN_REL * max(1.0, horizon)

        def classify(rows: FloatArray, Xr: FloatArray, Fr: FloatArray, Ur: FloatArray) -> FloatArray:
            """Diverged rows among ``rows`` (their state just accepted): set, and return the rest's mask."""
            # A state outside the law's domain (finite coordinates beyond the box) has left it, whatever
            # the law's value there (it is often not finite): the domain decides first.
            dom = np.zeros(len(rows), dtype=bool)
            if domain is not None:
                dom = np.all(np.isfinite(Xr[:, :n]), axis=1) & ~np.asarray(domain.inside(Xr[:, :n]), dtype=bool)
            bad = ~dom & ~(np.all(np.isfinite(Xr), axis=1) & np.all(np.isfinite(Fr), axis=1) & np.all(np.isfinite(Ur), axis=1))
            out = ~dom & ~bad & ((np.max(np.abs(Xr[:, :n] - xd[:n]), axis=1) > bound) | (np.max(np.abs(Xr[:, n:]), axis=1) > P_BOUND))
            law = ~dom & ~bad & ~out & (np.max(np.abs(Ur), axis=1, initial=0.0) > U_BOUND)
            for mask, why in ((bad, Divergence.NON_FINITE), (out, Divergence.BOUND), (law, Divergence.LAW), (dom, Divergence.DOMAIN)):
                r = rows[mask]
                outcome[r] = 1
                divergence[r] = list(Divergence).index(why)
                t_end[r] = t[r]
            return ~(bad | out | law | dom)

        all_rows = np.arange(N)
        alive = classify(all_rows, X, F, U)
        dist = np.linalg.norm(X - xd, axis=1)
        now = alive & (dist < tol)
        outcome[now], t_conv[now], t_end[now] = 0, 0.0, 0.0
        # the initial step (Hairer, Norsett & Wanner, II.4), one per row
        sc = atol + rtol * np.abs(X)
        d0, d1 = _rms(X / sc), _rms(F / sc)
        h0 = np.where((d0 < 1e-5) | (d1 < 1e-5) | ~np.isfinite(d1), 1e-6, 0.01 * d0 / np.where(d1 > 0, d1, 1.0))
        h0 = np.minimum(h0, horizon)
        X1 = X + h0[:, None] * F
        F1, _ = rhs(X1)
        evaluations += N
        d2 = _rms((F1 - F) / sc) / h0
        big = np.maximum(d1, d2)
        h1 = np.where(big <= 1e-15, np.maximum(1e-6, h0 * 1e-3), (0.01 / np.where(big > 0, big, 1.0)) ** 0.2)
        h = np.minimum(100 * h0, h1)
        h = np.where(np.isfinite(h) & (h > 0), h, 1e-6)

        active = np.flatnonzero(outcome < 0)
        was_rejected = np.zeros(N, dtype=bool)
        while active.size:
            idx = active
            x, f = X[idx], F[idx]
            hh = np.minimum(h[idx], horizon - t[idx])
            K = np.empty((7, idx.size, d))
            K[0] = f
            for s in range(1, 6):
                dx = sum(a * K[j] for j, a in enumerate(_A[s]) if a != 0.0)
                K[s] = rhs(x + hh[:, None] * dx)[0]
            x_new = x + hh[:, None] * np.tensordot(_B[:6], K[:6], axes=1)
            f_new, u_new = rhs(x_new)
            K[6] = f_new
            evaluations += 6 * idx.size
            err = hh[:, None] * np.tensordot(_E, K, axes=1)
            scale = atol + rtol * np.maximum(np.abs(x), np.abs(x_new))
            en = _rms(err / scale)
            ok = en <= 1.0  # NaN (a stage left the law's domain) is a rejection
            finite = np.isfinite(en)
            fac = np.where(en == 0, 10.0, np.clip(0.9 * np.where(finite & (en > 0), en, 1.0) ** -0.2, 0.2, 10.0))
            # no growth on a rejection, nor on the step that follows one (as scipy's RK45)
            fac = np.where(ok & ~was_rejected[idx], fac, np.where(finite, np.minimum(fac, 1.0), 0.25))
            h[idx] = hh * fac
            rejected[idx[~ok]] += 1
            was_rejected[idx] = ~ok

            acc = idx[ok]
            if acc.size:
                t_old = t[acc].copy()
                x_old = x[ok]
                t[acc] = t_old + hh[ok]
                X[acc], F[acc] = x_new[ok], f_new[ok]
                steps[acc] += 1
                ua = u_new[ok]
                fin = np.all(np.isfinite(ua), axis=1)
                peak[acc] = np.where(fin, np.maximum(peak[acc], np.max(np.abs(ua), axis=1, initial=0.0)), peak[acc])
                keep = classify(acc, x_new[ok], f_new[ok], ua)
                # converged: the continuous extension enters |x - x_d| < tol within the step
                # (a dip inside the step counts, as a check at the step's ends alone would miss it)
                theta = np.full(acc.size, np.nan)
                if keep.any():
                    theta[keep] = _first_entry(x_old[keep], K[:, ok][:, keep], hh[ok][keep], xd, tol)
                conv = keep & np.isfinite(theta)
                if conv.any():
                    t_conv[acc[conv]] = t_old[conv] + hh[ok][conv] * theta[conv]
                    outcome[acc[conv]] = 0
                    t_end[acc[conv]] = t[acc[conv]]
                rest = keep & ~conv
                done = rest & (t[acc] >= horizon * (1 - 1e-12))
                outcome[acc[done]] = 2
                t_end[acc[done]] = horizon
                many = rest & ~done & (steps[acc] >= max_steps)
                outcome[acc[many]] = 1
                divergence[acc[many]] = list(Divergence).index(Divergence.STALLED)
                t_end[acc[many]] = t[acc[many]]
            small = (outcome[idx] < 0) & (h[idx] < h_min)
            outcome[idx[small]] = 1
            divergence[idx[small]] = list(Divergence).index(Divergence.STALLED)
            t_end[idx[small]] = t[idx[small]]
            active = idx[outcome[idx] < 0]
    return StartsResult(outcome, divergence, t_conv, t_end, peak, steps, rejected, int(evaluations))


#: Points of the continuous extension inside each step where the distance to x_d is looked at.
_PROBES = np.linspace(0.0, 1.0, 9)


def _first_entry(x0: FloatArray, K: FloatArray, h: FloatArray, xd: FloatArray, tol: float) -> FloatArray:
    """The first fraction theta of each step with ``|x(t + theta h) - x_d| < tol``; NaN where none.

    The continuous extension is looked at in :data:`_PROBES` (the step's start is at
    ``tol`` or beyond); the first probe within ``tol`` is refined by bisection (50
    halvings) against the probe before it, vectorized over the rows.
    """
    Q = np.einsum("sj,srd->rdj", _P, K)  # (rows, d, 4)

    def dist(theta: FloatArray) -> FloatArray:
        powers = np.stack([theta, theta**2, theta**3, theta**4], axis=-1)  # (rows, 4)
        xt = x0 + h[:, None] * np.einsum("rdj,rj->rd", Q, powers)
        return np.asarray(np.linalg.norm(xt - xd, axis=1))

    rows = len(h)
    inside = np.stack([dist(np.full(rows, th)) < tol for th in _PROBES[1:]], axis=1)  # (rows, 8)
    found = inside.any(axis=1)
    out = np.full(rows, np.nan)
    if not found.any():
        return out
    first = np.argmax(inside, axis=1)[found]
    lo, hi = _PROBES[first], _PROBES[first + 1]
    x0, h, Q = x0[found], h[found], Q[found]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        ins = dist(mid) < tol
        hi = np.where(ins, mid, hi)
        lo = np.where(ins, lo, mid)
    out[found] = hi
    return out


# ---------------------------------------------------------------------------
# Horizon and Lyapunov estimate
# ---------------------------------------------------------------------------


def default_horizon(A_cl: FloatArray) -> tuple[float, float]:
    """``(horizon, time constant)`` of the linearization ``A_cl`` (:func:`horizon_of`)."""
    return horizon_of(np.linalg.eigvals(np.asarray(A_cl, dtype=float)))


def horizon_of(eigenvalues: Sequence[complex] | FloatArray) -> tuple[float, float]:
    """``(horizon, time constant)``: :data:`HORIZON_TIME_CONSTANTS` time constants, at most :data:`HORIZON_CAP`.

    The one rule of ``region``'s and ``report``'s horizons.  The time constant
    ``1/sigma`` is :func:`~idapbc_cli.analysis.figures.spectral_figures`' of the
    eigenvalues (``inf`` when the linearization does not decay; then the horizon is
    the cap).
    """
    figs = spectral_figures(np.asarray(eigenvalues, dtype=complex))
    tau = float(figs.time_constant[0])
    return min(HORIZON_TIME_CONSTANTS * tau, HORIZON_CAP), tau


@dataclass(frozen=True)
class LyapunovEstimate:
    """The sampled estimate ``{x : V(x) <= c}`` with ``V = (x - x_d)^T P (x - x_d)``.

    Attributes
    ----------
    available : bool
        False when the linearization is not hurwitz in doubles (no P > 0 exists).
    c : float or None
        The largest level found such that ``dV/dt < 0`` at every sampled point of
        ``{V <= c}`` other than x_d.
    P : tuple of tuple of float
        The solution of ``A_cl^T P + P A_cl = -I``.
    samples, seed, rounds : int
        Points per round, the seed of the generator, rounds of the level search.
    capped : bool
        True when no sampled point up to the search's first level had ``dV/dt >= 0``
        (then c is that level, and the true one may be larger).
    reason : str
        Why it is not available ("" when it is).
    """

    available: bool
    c: float | None
    P: tuple[tuple[float, ...], ...]
    samples: int
    seed: int
    rounds: int
    capped: bool = False
    reason: str = ""

    def __repr__(self) -> str:
        """``LyapunovEstimate(c=0.01, n_states=4, ...)``, at most 200 characters (the dataclass's spelled out P)."""
        from ..base.reprs import short_repr

        return short_repr("LyapunovEstimate", [
            ("available", self.available), ("c", self.c), ("capped", self.capped or None),
            ("n_states", len(self.P) or None), ("samples", self.samples), ("rounds", self.rounds),
            ("reason", self.reason or None),
        ])  # fmt: skip

    def value(self, X: FloatArray, xd: FloatArray) -> FloatArray:
        """``V`` at the rows of ``X`` (N x 2n)."""
        D = np.asarray(X, dtype=float) - xd
        return np.asarray(np.einsum("Na,ab,Nb->N", D, np.asarray(self.P), D))


def lyapunov_estimate(
    field: ClosedLoopField,
    A_cl: FloatArray,
    c_start: float,
    *,
    samples: int = LYAPUNOV_SAMPLES,
    seed: int = LYAPUNOV_SEED,
    chunk: int = 20_000,
) -> LyapunovEstimate:
    """The largest level ``c <= c_start`` with ``dV/dt < 0`` on a sample of ``{V <= c}``.

    ``P`` solves ``A_cl^T P + P A_cl = -I``.  Each round draws ``samples`` points
    uniformly in the ellipsoid ``{V <= c}`` (fixed seed) and evaluates
    ``dV/dt = 2 (x - x_d)^T P f(x)`` with the nonlinear field ``f``; when some point
    has ``dV/dt >= 0`` (or a non-finite field), ``c`` becomes the smallest ``V`` among
    them, slightly reduced, and the next round samples the smaller set.  The first
    round whose whole sample decreases ends the search.  A sampled estimate: a point
    between the samples may still have ``dV/dt >= 0``.
    """
    from scipy.linalg import solve_continuous_lyapunov

    A = np.asarray(A_cl, dtype=float)
    d = A.shape[0]
    n = field.n
    xd = np.concatenate([np.asarray(field.qd, dtype=float), np.zeros(n)])
    max_re = float(np.max(np.linalg.eigvals(A).real))
    if not max_re < 0:
        return LyapunovEstimate(False, None, (), samples, seed, 0, reason=f"the linearization is not hurwitz (max Re = {max_re:.4g})")
    P = solve_continuous_lyapunov(A.T, -np.eye(d))
    P = 0.5 * (P + P.T)
    Pt = tuple(tuple(float(v) for v in row) for row in P)
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        return LyapunovEstimate(False, None, Pt, samples, seed, 0, reason="P is not positive definite in doubles")
    Linv_T = np.linalg.inv(L).T  # x = sqrt(c) L^-T y maps the unit ball onto {x^T P x <= c}
    rng = np.random.default_rng(seed)
    c = float(c_start)
    capped = True
    for rounds in range(1, LYAPUNOV_ROUNDS + 1):
        step("Lyapunov estimate")
        worst = math.inf
        for start in range(0, samples, chunk):
            k = min(chunk, samples - start)
            g = rng.standard_normal((k, d))
            r = rng.random(k) ** (1.0 / d)
            Y = g / np.linalg.norm(g, axis=1, keepdims=True) * r[:, None]
            D = math.sqrt(c) * Y @ Linv_T.T
            with np.errstate(all="ignore"):
                F, _, _ = field.evaluate_batch(xd + D)
                vdot = 2.0 * np.einsum("Na,ab,Nb->N", D, P, F)
            V = np.einsum("Na,ab,Nb->N", D, P, D)
            bad = ~(vdot < 0) & (V > 0)
            if bad.any():
                worst = min(worst, float(np.min(V[bad])))
        if worst == math.inf:
            return LyapunovEstimate(True, c, Pt, samples, seed, rounds, capped=capped)
        capped = False
        c = worst * (1 - 1e-6)
    return LyapunovEstimate(True, c, Pt, samples, seed, LYAPUNOV_ROUNDS, reason="the search stopped after its last round")


# ---------------------------------------------------------------------------
# The map
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RegionResult:
    """The region map of one design.

    The starts are the grid of ``axes`` (last axis fastest), the other coordinates
    at q_d, the momenta ``p0``; every per-start field is a tuple in that order.
    """

    file: str
    system: str
    n: int
    m: int
    coordinates: tuple[str, ...]
    gains: dict[str, float]
    Kv: tuple[tuple[float, ...], ...]
    correction: tuple[tuple[float, ...], ...] | None
    axes: tuple[tuple[str, tuple[float, ...]], ...]
    qd: tuple[float, ...]
    p0: tuple[float, ...]
    horizon: float
    horizon_source: str
    time_constant: float
    tol: float
    bound: float
    u_max: float | None
    domain: str | None
    rtol: float
    atol: float
    outcomes: tuple[Outcome, ...]
    divergences: tuple[Divergence | None, ...]
    t_converge: tuple[float | None, ...]
    peak_u: tuple[float, ...]
    steps: tuple[int, ...]
    evaluations: int
    lyapunov: LyapunovEstimate
    #: V(x0) of each start (None when the estimate is not available).
    lyapunov_values: tuple[float, ...] | None
    #: The box of the law's domain (``(lo, hi)`` per coordinate, +-inf without an edge) when the
    #: domain is :class:`idapbc_cli.analysis.domain.LawDomain`; None otherwise.
    domain_box: tuple[tuple[float, float], ...] | None = None

    def __repr__(self) -> str:
        """``RegionResult('pendubot', converged=0.43, starts=1681, horizon=..., ...)``, at most 200 characters."""
        from ..base.reprs import short_repr

        return short_repr("RegionResult", [
            ("converged", self.converged_fraction), ("starts", self.total),
            ("diverged", self.count(Outcome.DIVERGED)), ("horizon", self.horizon),
            ("lyapunov_c", self.lyapunov.c if self.lyapunov.available else None), ("gains", self.gains),
        ], lead=self.system)

    def __str__(self) -> str:
        from ..base import present

        return present.text(self)  # region's text (idapbc_cli.output.render_interop)

    def _repr_markdown_(self) -> str:
        from ..base import present

        return present.markdown(self)

    @property
    def shape(self) -> tuple[int, ...]:
        """The grid's shape (one entry per axis)."""
        return tuple(len(v) for _, v in self.axes)

    @property
    def total(self) -> int:
        """The number of starts."""
        return len(self.outcomes)

    def count(self, outcome: Outcome) -> int:
        """How many starts have ``outcome``."""
        return sum(1 for o in self.outcomes if o is outcome)

    @property
    def converged_fraction(self) -> float:
        """Converged starts over all starts."""
        return self.count(Outcome.CONVERGED) / self.total if self.total else 0.0

    def starts(self) -> FloatArray:
        """The grid's coordinates of each start (N x number of axes)."""
        grids = np.meshgrid(*[np.asarray(v) for _, v in self.axes], indexing="ij")
        return np.stack([g.ravel() for g in grids], axis=1)


def grid_states(
    coordinates: Sequence[str],
    qd: Sequence[float],
    axes: Sequence[tuple[str, Sequence[float]]],
    p0: Sequence[float],
) -> FloatArray:
    """The states of the grid's starts (N x 2n, last axis fastest; the other coordinates at q_d)."""
    n = len(coordinates)
    grids = np.meshgrid(*[np.asarray(v, dtype=float) for _, v in axes], indexing="ij")
    N = grids[0].size if grids else 1
    X = np.tile(np.concatenate([np.asarray(qd, dtype=float), np.asarray(p0, dtype=float)]), (N, 1))
    for (name, _), g in zip(axes, grids, strict=True):
        X[:, list(coordinates).index(name)] = g.ravel()
    assert X.shape == (N, 2 * n)
    return X


def check_axes(coordinates: Sequence[str], axes: Sequence[tuple[str, Sequence[float]]], label: str = "--grid") -> None:
    """One or two axes, each a coordinate named once.

    Raises
    ------
    UsageError
        Naming ``label`` (``--grid``; the API's ``grid=``).
    """
    if not 1 <= len(axes) <= 2:
        raise UsageError(f"{label}: give one or two coordinates (found {len(axes)})")
    seen: set[str] = set()
    for name, values in axes:
        if name not in coordinates:
            raise UsageError(f"{label} {name}: unknown coordinate '{name}' (coordinates: {', '.join(coordinates)})")
        if name in seen:
            raise UsageError(f"{label} {name}: '{name}' is given twice")
        seen.add(name)
        if len(values) < 1:
            raise UsageError(f"{label} {name}: no points")


def default_axes(coordinates: Sequence[str], qd: Sequence[float], num: int = 41) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """The first two coordinates (one when n = 1), each over ``q_d +- 1`` with ``num`` points."""
    out = []
    for name, c in list(zip(coordinates, qd, strict=True))[:2]:
        v = np.linspace(c - 1.0, c + 1.0, num)
        out.append((name, tuple(float(x) for x in v)))
    return tuple(out)


def region_map(
    field: ClosedLoopField,
    A_cl: FloatArray,
    *,
    file: str,
    system: str,
    coordinates: Sequence[str],
    gains: Mapping[str, float],
    axes: Sequence[tuple[str, Sequence[float]]] | None = None,
    p0: Sequence[float] | None = None,
    horizon: float | None = None,
    u_max: float | None = None,
    tol: float = TOL,
    bound: float = BOUND,
    domain: Domain | None = None,
    lyapunov_samples: int = LYAPUNOV_SAMPLES,
    rtol: float = RTOL,
    atol: float = ATOL,
) -> RegionResult:
    """The region map of a compiled closed loop (see the module's description).

    Parameters
    ----------
    field
        The compiled closed loop at the design's gains, Kv and correction.
    A_cl
        Its linearization at ``(q_d, 0)`` (the horizon's time constant and the Lyapunov P).
    file, system, coordinates, gains
        What the result names.
    axes
        ``(coordinate, values)`` of one or two grid axes; default :func:`default_axes`.
    p0
        Initial momenta (default 0).
    horizon
        Seconds (default :func:`default_horizon`).
    u_max
        Saturate each input to ``[-u_max, u_max]`` (None: no saturation).
    tol, bound, domain
        The classification (:func:`integrate_starts`).
    lyapunov_samples
        Points per round of :func:`lyapunov_estimate` (0: no estimate).

    Returns
    -------
    RegionResult
    """
    n = field.n
    qd = tuple(float(v) for v in field.qd)
    axes_t = tuple((a, tuple(float(x) for x in v)) for a, v in (axes if axes is not None else default_axes(coordinates, qd)))
    check_axes(coordinates, axes_t)
    p0v = tuple(float(v) for v in (p0 if p0 is not None else [0.0] * n))
    if u_max is not None:
        if not (math.isfinite(u_max) and u_max > 0):
            raise UsageError(f"--u-max {u_max}: expected a positive finite number")
        field = replace(field, u_max=float(u_max))
    auto, tau = default_horizon(A_cl)
    if horizon is None:
        T, source = auto, "decay rate"
    else:
        if not (math.isfinite(horizon) and horizon > 0):
            raise UsageError(f"--horizon {horizon}: expected a positive time")
        T, source = float(horizon), "given"
    X0 = grid_states(coordinates, qd, axes_t, p0v)
    step("region map")
    res = integrate_starts(field, X0, T, tol=tol, bound=bound, domain=domain, rtol=rtol, atol=atol)
    xd = np.concatenate([np.asarray(qd), np.zeros(n)])
    if lyapunov_samples > 0:
        # the search starts from the largest V over the map's starts (and at least 1)
        P0 = _lyapunov_P(A_cl)
        c0 = 1.0 if P0 is None else max(1.0, float(np.max(np.einsum("Na,ab,Nb->N", X0 - xd, P0, X0 - xd))))
        lyap = lyapunov_estimate(field, A_cl, c0, samples=lyapunov_samples)
    else:
        lyap = LyapunovEstimate(False, None, (), 0, LYAPUNOV_SEED, 0, reason="not asked for")
    values = tuple(float(v) for v in lyap.value(X0, xd)) if lyap.available else None
    divs = list(Divergence)
    Kv = np.asarray(field.Kv, dtype=float)
    return RegionResult(
        file=file, system=system, n=n, m=field.m, coordinates=tuple(coordinates), gains=dict(gains),
        Kv=tuple(tuple(float(v) for v in row) for row in Kv),
        correction=None if field.correction is None else tuple(tuple(float(v) for v in row) for row in field.correction),
        axes=axes_t, qd=qd, p0=p0v, horizon=T, horizon_source=source, time_constant=tau, tol=tol, bound=bound,
        u_max=field.u_max, domain=None if domain is None else domain.description, rtol=rtol, atol=atol,
        outcomes=tuple(list(Outcome)[int(o)] for o in res.outcome),
        divergences=tuple(divs[int(k)] if k >= 0 else None for k in res.divergence),
        t_converge=tuple(None if not np.isfinite(v) else float(v) for v in res.t_converge),
        peak_u=tuple(float(v) for v in res.peak_u), steps=tuple(int(s) for s in res.steps),
        evaluations=res.evaluations, lyapunov=lyap, lyapunov_values=values,
        domain_box=domain.box() if isinstance(domain, LawDomain) else None,
    )  # fmt: skip


def _lyapunov_P(A_cl: FloatArray) -> FloatArray | None:
    from scipy.linalg import solve_continuous_lyapunov

    A = np.asarray(A_cl, dtype=float)
    if not float(np.max(np.linalg.eigvals(A).real)) < 0:
        return None
    P = solve_continuous_lyapunov(A.T, -np.eye(A.shape[0]))
    return np.asarray(0.5 * (P + P.T))


def linearization(system: Any, gains: Mapping[str, float], Kv: FloatArray | None, correction: Any = None) -> FloatArray:
    """A_cl of (10) at ``(q_d, 0)``: :func:`idapbc_cli.analysis.closed_loop.cm_linearize`
    of the condition matrices (corrected by ``correction`` when given)."""
    from .closed_loop import cm_linearize
    from .condition import condition_matrices, corrected

    step("linearization")
    cm = condition_matrices(system)
    if correction is not None:
        cm = corrected(cm, correction)
    K = np.asarray(system.kv_floats(), dtype=float) if Kv is None else np.asarray(Kv, dtype=float)
    return np.asarray(cm_linearize(cm, gains, K))

