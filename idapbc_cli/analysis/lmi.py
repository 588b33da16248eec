"""Numerical solution of the gain LMI, condition (8) with several gains.

This module owns the semidefinite programs behind condition (8) of the paper,

    C(k) = sum_i k_i alpha_i + beta > 0,

with ``alpha_i`` symmetric positive semidefinite and ``beta`` symmetric, all plain
``numpy`` float arrays (no sympy here).  It provides

* :class:`LmiProblem`: one cvxpy problem built once for ``(n, number of gains,
  objective, nonnegative)`` with cvxpy ``Parameter`` objects for the data (DPP), so
  re-solving with new numbers only updates parameter values;
* :func:`solve_lmi`: the convenience entry point, which reuses cached problems;
* :func:`per_gain_infimum`: for each gain, the smallest value it can take with
  the other gains free;
* :class:`LmiResult`: the frozen result record, with a JSON-ready :meth:`LmiResult.as_dict`.

Strictness.  ``C(k) > 0`` is imposed as ``C(k) >= eps I`` with
``eps = margin_rel * max(1, ||beta||_2)``.  Every statement of a result refers to
this *eps-strict* LMI: FEASIBLE means gains with ``C(k) >= eps I`` were found (and
``C(k) > 0`` was verified with numpy), INFEASIBLE means the solver proved that no
gains reach the margin ``eps`` (``C(k) > 0`` might still hold with a smaller margin),
and a per-gain infimum is the infimum of the eps-strict problem, which lies
slightly above the infimum of the strict LMI.

Solvers.  cvxpy is imported lazily.  CLARABEL is tried first; if it reports an
inaccurate status, an iteration limit, or fails, SCS is tried; if SCS fails too,
the outcome is INCONCLUSIVE.  Every answer with gains is checked independently:
``numpy.linalg.eigvalsh`` of ``C(k)`` at the returned gains must have a strictly
positive smallest eigenvalue, otherwise the outcome is INCONCLUSIVE.

Scaling.  Before solving, each ``alpha_i`` is divided by its spectral norm
``a_i`` and everything by ``s = max(||beta||_2, eps)``; the solver works with the
scaled gains ``g_i = k_i a_i / s``, which are of order one even when ``beta`` is
of order 1e3 and ``alpha_i`` of order 1e-1.  Gains are unscaled before they are
verified and reported.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..base.deadline import step

__all__ = [
    "DEFAULT_MARGIN_REL",
    "LmiOutcome",
    "LmiProblem",
    "LmiResult",
    "Objective",
    "per_gain_infimum",
    "solve_lmi",
]

DEFAULT_MARGIN_REL = 1e-6
"""Default relative margin: ``eps = margin_rel * max(1, ||beta||_2)``."""

_SOLVERS: tuple[str, ...] = ("CLARABEL", "SCS")
"""Solvers in the order they are tried (cvxpy names)."""

_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "CLARABEL": {},
    # SCS is first order; cvxpy's default tolerance (1e-5) is far coarser than the
    # scaled margin (about 1e-6), so tighten it, or its answers fail verification.
    "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 20_000},
}

_DECISIVE = frozenset({"optimal", "infeasible", "unbounded"})
"""cvxpy statuses that are taken at face value (all others trigger a retry)."""

_SYM_RTOL = 1e-9
"""Relative tolerance for the symmetry check of the inputs."""


class Objective(Enum):
    """What the SDP optimises over the admissible gains."""

    MIN_GAIN = "min_gain"
    """Minimise ``sum_i k_i`` subject to ``C(k) >= eps I``."""
    MAX_MARGIN = "max_margin"
    """Maximise ``t`` subject to ``C(k) >= t I`` and ``0 <= k_i <= k_max``."""
    FEASIBLE = "feasible"
    """Any gains with ``C(k) >= eps I`` (no objective)."""


class LmiOutcome(Enum):
    """Verdict on the eps-strict LMI ``C(k) >= eps I``."""

    FEASIBLE = "feasible"
    INFEASIBLE = "infeasible"
    INCONCLUSIVE = "inconclusive"


InfimumEntry = float | None
"""One per-gain infimum: a float (``-inf`` if unbounded below) or None (undetermined)."""


@dataclass(frozen=True)
class LmiResult:
    """Outcome of one gain LMI solve.

    Attributes
    ----------
    outcome : LmiOutcome
        FEASIBLE only if the solver returned gains and ``min eig C(k) > 0`` was
        verified with numpy; INFEASIBLE if the solver proved the eps-strict LMI
        infeasible (for MAX_MARGIN: if the best margin over the gain box is below
        ``eps``); INCONCLUSIVE otherwise.
    objective : Objective
        The objective that was solved.
    status : str
        Raw cvxpy status string of the last solver call (``"solver_error"`` if
        the solver raised).
    solver : str
        Name of the solver whose answer is reported (``"CLARABEL"`` or ``"SCS"``).
    gains : tuple of float or None
        The gains ``k_i`` (unscaled).  For an INFEASIBLE MAX_MARGIN result these are
        the best gains in the box; otherwise None unless the outcome is FEASIBLE
        or the gains failed verification.
    margin : float
        The ``eps`` of ``C(k) >= eps I``, in the units of ``beta``.
    min_eig_verified : float or None
        Smallest eigenvalue of ``C(k)`` at ``gains``, computed with numpy.
    per_gain_infimum : tuple or None
        Per-gain infima of the eps-strict problem (see :func:`per_gain_infimum`),
        or None if not computed.
    reason : str
        Human-readable explanation of the outcome.
    """

    outcome: LmiOutcome
    objective: Objective
    status: str
    solver: str
    gains: tuple[float, ...] | None
    margin: float
    min_eig_verified: float | None
    per_gain_infimum: tuple[InfimumEntry, ...] | None
    reason: str

    def as_dict(self) -> dict[str, object]:
        """JSON-ready form.

        Returns
        -------
        dict
            Keys ``objective, status, solver, gains, margin, min_eig_verified,
            per_gain_infimum, outcome, reason``; enums become their string values,
            tuples become lists, and an unbounded infimum ``-inf`` becomes the
            string ``"-inf"`` (so ``json.dumps(..., allow_nan=False)`` works).
        """
        infimum: list[float | str | None] | None = None
        if self.per_gain_infimum is not None:
            infimum = [_json_float(v) for v in self.per_gain_infimum]
        return {
            "objective": self.objective.value,
            "status": self.status,
            "solver": self.solver,
            "gains": None if self.gains is None else [float(g) for g in self.gains],
            "margin": float(self.margin),
            "min_eig_verified": (
                None if self.min_eig_verified is None else float(self.min_eig_verified)
            ),
            "per_gain_infimum": infimum,
            "outcome": self.outcome.value,
            "reason": self.reason,
        }


def _json_float(value: float | None) -> float | str | None:
    if value is None:
        return None
    if math.isinf(value):
        return "-inf" if value < 0 else "inf"
    return float(value)


def _call_solver(problem: Any, solver: str) -> str:
    """Solve ``problem`` with ``solver`` and return the raw cvxpy status.

    This is the only place that calls a numerical solver; tests replace it to
    simulate solver failures.  Warm starts are off so that an answer depends only
    on the data, not on what the (cached) problem solved before.  cvxpy's "solution
    may be inaccurate" warnings are silenced because the caller handles the status.

    Raises
    ------
    cvxpy.error.SolverError
        When the solver fails outright.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        # warm_start=False: cvxpy defaults to True, which makes Clarabel reuse (update) the
        # previous solver object and SCS start from the previous iterate; answers then
        # depended on what was solved before (on a nearly flat optimal face, gains 1e-4
        # apart), with no measurable speed gain on these small SDPs.
        problem.solve(solver=solver, warm_start=False, **_SOLVER_OPTIONS.get(solver, {}))
    return str(problem.status)


@dataclass(frozen=True)
class _Attempt:
    """What the solver chain produced."""

    solver: str
    status: str
    decisive: bool
    log: str


@dataclass(frozen=True)
class _Scaled:
    """Scaling data of one load: ``k_i = g_i * s / a[i]``."""

    alphas: tuple[NDArray[np.float64], ...]
    beta: NDArray[np.float64]
    a: NDArray[np.float64]
    s: float
    eps: float
    margin_rel: float


def _as_symmetric(x: ArrayLike, n: int | None, what: str) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{what} must be a square matrix, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ValueError(f"{what} must be {n} x {n}, got {arr.shape[0]} x {arr.shape[1]}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} has non-finite entries")
    scale = max(1.0, float(np.max(np.abs(arr))))
    if float(np.max(np.abs(arr - arr.T))) > _SYM_RTOL * scale:
        raise ValueError(f"{what} is not symmetric")
    sym: NDArray[np.float64] = (arr + arr.T) / 2.0  # exactly symmetric in floating point
    return sym


def _validate(
    alphas: Sequence[ArrayLike], beta: ArrayLike, n: int | None = None, ngains: int | None = None
) -> tuple[tuple[NDArray[np.float64], ...], NDArray[np.float64]]:
    b = _as_symmetric(beta, n, "beta")
    alist = tuple(_as_symmetric(a, b.shape[0], f"alpha[{i}]") for i, a in enumerate(alphas))
    if not alist:
        raise ValueError("at least one gain (one alpha) is needed")
    if ngains is not None and len(alist) != ngains:
        raise ValueError(f"expected {ngains} alpha matrices, got {len(alist)}")
    return alist, b


def _margin(beta: NDArray[np.float64], margin_rel: float) -> float:
    if not (math.isfinite(margin_rel) and margin_rel > 0):
        raise ValueError(f"margin_rel must be a positive number, got {margin_rel}")
    return margin_rel * max(1.0, float(np.linalg.norm(beta, 2)))


def _scale(
    alphas: tuple[NDArray[np.float64], ...], beta: NDArray[np.float64], margin_rel: float
) -> _Scaled:
    eps = _margin(beta, margin_rel)
    s = max(float(np.linalg.norm(beta, 2)), eps)
    a = np.array([float(np.linalg.norm(al, 2)) for al in alphas])
    a[a <= 0.0] = 1.0  # a zero alpha: the gain has no effect, any unit will do
    return _Scaled(alphas=alphas, beta=beta, a=a, s=s, eps=eps, margin_rel=margin_rel)


def _c_of_k(
    alphas: Sequence[NDArray[np.float64]], beta: NDArray[np.float64], gains: Sequence[float]
) -> NDArray[np.float64]:
    c = beta.copy()
    for k, al in zip(gains, alphas, strict=True):
        c = c + k * al
    return c


def _min_eig(
    alphas: Sequence[NDArray[np.float64]], beta: NDArray[np.float64], gains: Sequence[float]
) -> float:
    return float(np.linalg.eigvalsh(_c_of_k(alphas, beta, gains))[0])


class LmiProblem:
    """The gain SDP built once, re-solved with new data through cvxpy Parameters.

    Parameters
    ----------
    n : int
        Size of the matrices.
    ngains : int
        Number of gains (alpha matrices), at least 1.
    objective : Objective
        What to optimise (see :class:`Objective`).
    nonnegative : bool
        Constrain ``k_i >= 0`` (default); when False the gains are free (for
        MAX_MARGIN the box becomes ``-k_max <= k_i <= k_max``).

    Notes
    -----
    The data enter as symmetric ``Parameter`` objects ``alpha_i`` and ``beta``; the
    scaled gains ``g`` are a ``Variable``, so ``g_i * alpha_i`` is a parameter times
    a variable and the problem is DPP: after the first solve, cvxpy skips
    canonicalisation.  ``C(g) = beta + sum_i g_i alpha_i`` is symmetric by
    construction.  The margin, the cost vector (MIN_GAIN) and the box (MAX_MARGIN)
    are Parameters too, so they do not require a rebuild.
    """

    def __init__(
        self,
        n: int,
        ngains: int,
        objective: Objective = Objective.MIN_GAIN,
        *,
        nonnegative: bool = True,
    ) -> None:
        import cvxpy as cp

        if n < 1 or ngains < 1:
            raise ValueError(f"need n >= 1 and ngains >= 1, got n={n}, ngains={ngains}")
        self.n = n
        self.ngains = ngains
        self.objective = objective
        self.nonnegative = nonnegative

        self._alpha = [
            cp.Parameter((n, n), symmetric=True, name=f"alpha{i}") for i in range(ngains)
        ]
        self._beta = cp.Parameter((n, n), symmetric=True, name="beta")
        self._g = cp.Variable(ngains, name="g")
        self._eps = cp.Parameter(nonneg=True, name="eps")
        self._cost = cp.Parameter(ngains, name="cost")
        self._ub = cp.Parameter(ngains, nonneg=True, name="ub")
        self._t = cp.Variable(name="t")
        self._unit: NDArray[np.float64] = np.ones(ngains)  # k_i = g_i * unit_i (set by _load)

        c_expr = self._beta
        for i in range(ngains):
            c_expr = c_expr + self._g[i] * self._alpha[i]
        eye = np.eye(n)

        constraints: list[Any] = []
        if objective is Objective.MAX_MARGIN:
            constraints.append(c_expr - self._t * eye >> 0)
            constraints.append(self._g <= self._ub)
            constraints.append(self._g >= (0 if nonnegative else -self._ub))
            goal: Any = cp.Maximize(self._t)
        else:
            constraints.append(c_expr - self._eps * eye >> 0)
            if nonnegative:
                constraints.append(self._g >= 0)
            if objective is Objective.MIN_GAIN:
                goal = cp.Minimize(self._cost @ self._g)
            else:
                goal = cp.Minimize(0)
        self.problem: Any = cp.Problem(goal, constraints)
        if not self.problem.is_dpp():
            raise RuntimeError("internal error: the gain LMI is not DPP")  # pragma: no cover

    # ------------------------------------------------------------------ loading
    def _load(self, sc: _Scaled, cost: NDArray[np.float64] | None, k_max: float | None) -> None:
        # Gain units: k_i = g_i * unit_i, normally s / a_i.  A box (MAX_MARGIN) smaller than
        # that unit becomes the unit, so the scaled box is never below 0 <= g_i <= 1: a box far
        # below s / a_i sat at the solver's absolute tolerance, and the gains came back 19%
        # outside it for k_max = 1e-7 (docs/method.md, "The LMI").
        natural = sc.s / sc.a
        self._unit = natural if k_max is None else np.minimum(natural, float(k_max))
        for p, al, u in zip(self._alpha, sc.alphas, self._unit, strict=True):
            p.value = al * (u / sc.s)
        self._beta.value = sc.beta / sc.s
        self._eps.value = sc.eps / sc.s
        if cost is None:  # MIN_GAIN: sum k_i = sum (s / a_i) g_i, normalised to max weight 1
            w = 1.0 / sc.a
            cost = w / np.max(w)
        self._cost.value = cost
        self._ub.value = np.ones(self.ngains) if k_max is None else float(k_max) / self._unit

    def _run(self) -> _Attempt:
        from cvxpy.error import SolverError

        notes: list[str] = []
        solver, status = _SOLVERS[0], "solver_error"
        for solver in _SOLVERS:
            try:
                status = _call_solver(self.problem, solver)
            except SolverError as exc:
                status = "solver_error"
                notes.append(f"{solver}: solver error ({exc})")
                continue
            if status in _DECISIVE:
                return _Attempt(solver, status, True, "; ".join(notes))
            notes.append(f"{solver}: status {status}")
        return _Attempt(solver, status, False, "; ".join(notes))

    def _gains(self, sc: _Scaled) -> tuple[float, ...] | None:
        g = self._g.value
        if g is None:
            return None
        g = np.asarray(g, dtype=float).reshape(self.ngains)
        if not np.all(np.isfinite(g)):
            return None
        if self.nonnegative:
            g = np.maximum(g, 0.0)  # clip solver round-off; the clipped gains are verified
        if self.objective is Objective.MAX_MARGIN:
            # The box is part of the answer: clip the solver's round-off into it (verified below).
            ub = np.asarray(self._ub.value, dtype=float)
            g = np.clip(g, 0.0 if self.nonnegative else -ub, ub)
        return tuple(float(v) for v in g * self._unit)

    # ------------------------------------------------------------------ solving
    def solve(
        self,
        alphas: Sequence[ArrayLike],
        beta: ArrayLike,
        *,
        k_max: float | None = None,
        margin_rel: float = DEFAULT_MARGIN_REL,
        with_infimum: bool = False,
    ) -> LmiResult:
        """Update the parameter values and re-solve.

        Parameters
        ----------
        alphas : sequence of (n, n) arrays
            The ``alpha_i``, one per gain (symmetric; positive semidefinite in
            condition (8), though the SDP itself does not need it).
        beta : (n, n) array
            The symmetric ``beta``.
        k_max : float, optional
            Upper bound on every gain; required (> 0) for MAX_MARGIN and not
            accepted for the other objectives.
        margin_rel : float
            Relative margin; ``eps = margin_rel * max(1, ||beta||_2)``.
        with_infimum : bool
            Also compute :func:`per_gain_infimum` when the outcome is FEASIBLE.

        Returns
        -------
        LmiResult

        Raises
        ------
        ValueError
            For malformed data (wrong shapes, non-finite or non-symmetric
            matrices) or an invalid ``k_max``/``margin_rel``.
        """
        if self.objective is Objective.MAX_MARGIN:
            if k_max is None or not (math.isfinite(k_max) and k_max > 0):
                raise ValueError(f"MAX_MARGIN needs a finite k_max > 0, got {k_max}")
        elif k_max is not None:
            raise ValueError(f"k_max only applies to MAX_MARGIN, not {self.objective.value}")
        al, b = _validate(alphas, beta, self.n, self.ngains)
        sc = _scale(al, b, margin_rel)
        self._load(sc, None, k_max)
        att = self._run()
        result = self._interpret(sc, att, k_max)
        if with_infimum and result.outcome is LmiOutcome.FEASIBLE:
            inf = _infimum_scaled(sc, self.nonnegative)
            result = _replace(result, per_gain_infimum=inf)
        return result

    def _interpret(self, sc: _Scaled, att: _Attempt, k_max: float | None) -> LmiResult:
        def result(
            outcome: LmiOutcome,
            reason: str,
            gains: tuple[float, ...] | None = None,
            lam: float | None = None,
        ) -> LmiResult:
            return LmiResult(
                outcome=outcome, objective=self.objective, status=att.status,
                solver=att.solver, gains=gains, margin=sc.eps, min_eig_verified=lam,
                per_gain_infimum=None, reason=reason,
            )

        eps_txt = f"C(k) >= eps*I with eps = {sc.eps:.3g}"
        if not att.decisive:
            return result(LmiOutcome.INCONCLUSIVE, f"no solver gave a usable answer ({att.log})")
        if att.status == "infeasible":
            return result(
                LmiOutcome.INFEASIBLE, f"{att.solver} proved that no gains give {eps_txt}"
            )
        if att.status == "unbounded":
            if self.objective is not Objective.MIN_GAIN:  # pragma: no cover - bounded SDPs
                return result(LmiOutcome.INCONCLUSIVE, f"{att.solver} reported unbounded")
            feas = _cached_problem(self.n, self.ngains, Objective.FEASIBLE, self.nonnegative)
            fr = feas.solve(sc.alphas, sc.beta, margin_rel=sc.margin_rel)
            note = f"{att.solver}: the sum of gains is unbounded below"
            if fr.outcome is LmiOutcome.FEASIBLE:
                note += "; the gains reported are a feasible point, not a minimiser"
            return _replace(
                fr, objective=self.objective, status=att.status,
                reason=f"{note}; feasibility solve: {fr.reason}",
            )
        # status "optimal"
        gains = self._gains(sc)
        if gains is None:
            return result(
                LmiOutcome.INCONCLUSIVE,
                f"{att.solver} reported {att.status} but returned no finite gains",
            )
        lam = _min_eig(sc.alphas, sc.beta, gains)
        failed = (
            f"{att.solver} reported {att.status} but verification gives "
            f"min eig C(k) = {lam:.6g} <= 0"
        )
        if self.objective is Objective.MAX_MARGIN:
            assert k_max is not None
            t_val = self._t.value
            t = math.nan if t_val is None else float(t_val) * sc.s
            if not math.isfinite(t):
                return result(
                    LmiOutcome.INCONCLUSIVE,
                    f"{att.solver} reported {att.status} but no margin value", gains, lam,
                )
            box = f"{0.0 if self.nonnegative else -k_max:g} <= k_i <= {k_max:g}"
            # The solver's t decides; the text reports the margin the returned (box-respecting)
            # gains reach, never more than the largest achievable one.
            t_rep = min(t, lam)
            if t < sc.eps:
                extra = f"; C(k) > 0 holds only with margin {t_rep:.3g} < eps" if t > 0 else ""
                return result(
                    LmiOutcome.INFEASIBLE,
                    f"{att.solver}: largest margin over {box} is t = {t_rep:.6g} "
                    f"< eps = {sc.eps:.3g}{extra}",
                    gains, lam,
                )
            if lam > 0:
                return result(
                    LmiOutcome.FEASIBLE,
                    f"{att.solver}: largest margin over {box} is t = {t_rep:.6g}; "
                    f"verified min eig C(k) = {lam:.6g} > 0",
                    gains, lam,
                )
            return result(LmiOutcome.INCONCLUSIVE, failed, gains, lam)
        if lam > 0:
            what = "minimum-gain" if self.objective is Objective.MIN_GAIN else "feasible"
            return result(
                LmiOutcome.FEASIBLE,
                f"{att.solver}: {what} gains for {eps_txt}; "
                f"verified min eig C(k) = {lam:.6g} > 0",
                gains, lam,
            )
        return result(LmiOutcome.INCONCLUSIVE, failed, gains, lam)

    def _minimise_one(self, sc: _Scaled, i: int) -> InfimumEntry:
        """Infimum of ``k_i`` over ``C(k) >= eps I`` (this must be a MIN_GAIN problem)."""
        cost = np.zeros(self.ngains)
        cost[i] = 1.0
        self._load(sc, cost, None)
        att = self._run()
        if not att.decisive or att.status == "infeasible":
            return None
        if att.status == "unbounded":
            return -math.inf if not self.nonnegative else None
        gains = self._gains(sc)
        if gains is None or _min_eig(sc.alphas, sc.beta, gains) <= 0:
            return None
        k = gains[i]
        if self.nonnegative and abs(k) * float(np.linalg.norm(sc.alphas[i], 2)) <= sc.eps:
            # Within eps of the bound k_i = 0: report 0.0 if k_i = 0 itself keeps the
            # others' point eps-feasible (up to half the margin, for solver round-off).
            at_zero = list(gains)
            at_zero[i] = 0.0
            if _min_eig(sc.alphas, sc.beta, at_zero) >= 0.5 * sc.eps:
                return 0.0
        return k


def _replace(result: LmiResult, **changes: Any) -> LmiResult:
    return dataclasses.replace(result, **changes)


_CACHE: dict[tuple[int, int, Objective, bool], LmiProblem] = {}
"""Built problems keyed by ``(n, ngains, objective, nonnegative)``, reused by sweeps."""


def _cached_problem(n: int, ngains: int, objective: Objective, nonnegative: bool) -> LmiProblem:
    key = (n, ngains, objective, nonnegative)
    prob = _CACHE.get(key)
    if prob is None:
        prob = LmiProblem(n, ngains, objective, nonnegative=nonnegative)
        _CACHE[key] = prob
    return prob


def _infimum_scaled(sc: _Scaled, nonnegative: bool) -> tuple[InfimumEntry, ...]:
    n = sc.beta.shape[0]
    prob = _cached_problem(n, len(sc.alphas), Objective.MIN_GAIN, nonnegative)
    return tuple(prob._minimise_one(sc, i) for i in range(len(sc.alphas)))


def per_gain_infimum(
    alphas: Sequence[ArrayLike],
    beta: ArrayLike,
    *,
    nonnegative: bool = True,
    margin_rel: float = DEFAULT_MARGIN_REL,
) -> tuple[InfimumEntry, ...]:
    """For each gain, the smallest value it can take with the other gains free.

    For gain ``i`` this solves ``min k_i`` subject to ``C(k) >= eps I`` (and
    ``k >= 0`` if ``nonnegative``), one small SDP per gain through one cached
    problem with a Parameter cost vector.

    Parameters
    ----------
    alphas : sequence of (n, n) arrays
        The ``alpha_i``.
    beta : (n, n) array
        The ``beta``.
    nonnegative : bool
        Whether all gains are constrained to be ``>= 0``.
    margin_rel : float
        Relative margin, ``eps = margin_rel * max(1, ||beta||_2)``.

    Returns
    -------
    tuple of (float or None)
        One entry per gain: the infimum of the *eps-strict* problem, which is
        slightly above the infimum of ``C(k) > 0`` (by about ``eps`` divided by
        the curvature of the boundary); ``0.0`` when the infimum is the bound
        ``k_i >= 0`` itself; ``-inf`` when ``k_i`` is unbounded below (only
        with ``nonnegative=False``); None when the LMI is infeasible or no
        solver answer passed verification.  An infimum that is only approached
        as other gains grow without bound (common with rank-one alphas) has no
        minimiser: CLARABEL then usually stops with ``optimal_inaccurate``, SCS
        runs to its iteration limit (about 0.1 s for n = 3), and the entry is None.
    """
    al, b = _validate(alphas, beta)
    return _infimum_scaled(_scale(al, b, margin_rel), nonnegative)


def solve_lmi(
    alphas: Sequence[ArrayLike],
    beta: ArrayLike,
    objective: Objective = Objective.MIN_GAIN,
    *,
    k_max: float | None = None,
    nonnegative: bool = True,
    margin_rel: float = DEFAULT_MARGIN_REL,
    with_infimum: bool = True,
) -> LmiResult:
    """Solve the gain LMI ``sum_i k_i alpha_i + beta >= eps I``.

    Built problems are cached by ``(n, ngains, objective, nonnegative)``, so
    repeated calls (sweeps) only update parameter values.

    Parameters
    ----------
    alphas : sequence of (n, n) arrays
        The ``alpha_i``, one per gain.
    beta : (n, n) array
        The ``beta``.
    objective : Objective
        MIN_GAIN (default), MAX_MARGIN (needs ``k_max``) or FEASIBLE.
    k_max : float, optional
        Gain bound for MAX_MARGIN.
    nonnegative : bool
        Constrain the gains to be ``>= 0`` (default).
    margin_rel : float
        Relative margin, ``eps = margin_rel * max(1, ||beta||_2)``.
    with_infimum : bool
        Also compute the per-gain infima when the outcome is FEASIBLE.

    Returns
    -------
    LmiResult
    """
    step("LMI")
    al, b = _validate(alphas, beta)
    prob = _cached_problem(b.shape[0], len(al), objective, nonnegative)
    return prob.solve(al, b, k_max=k_max, margin_rel=margin_rel, with_infimum=with_infimum)
