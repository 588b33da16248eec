"""Design for performance: the gains, Kv and correction that maximize the decay rate.

This module owns ``idapbc tune`` and ``ip.tune`` (issue 19; docs/method.md,
"Tuning"): it searches the design variables for the largest decay rate
``sigma = -max Re(lambda(A_cl))`` of the (corrected) linearized closed loop, or,
with ``objective=damping``, the largest smallest damping ratio ``zeta_min`` with
``sigma`` above a floor, and hands the best design to ``check``.

Variables (each candidate is a point of a box in search coordinates)
    * the gains ``k_i`` (log), inside the admissible set of (8) with a margin:
      ``sum_i k_i / (1 + margin) alpha_i + beta > 0`` (for one gain this is
      ``k >= (1 + margin) k*``), the test ``check`` applies to given gains;
    * Kv (log): ``c I`` (scalar), a positive diagonal, or ``L L^T`` (full, L
      lower triangular with a log diagonal);
    * with ``free_correction``: ``C = C_0 + sum_j z_j B_j``, the directions of
      :func:`idapbc_cli.analysis.correction.symmetry_directions`, so that ``J_C`` stays
      symmetric and beta_C moves with C;
    * with ``free``: named parameters of the file (linear), each candidate
      passing the vectorized model checks of the sweep.

Method
    Whole populations are evaluated at once: A_cl stacks from
    :func:`idapbc_cli.analysis.acl.closed_loop_matrix` on the sweep's prepared arrays
    (:func:`idapbc_cli.sweeps.prepare.prepare`), ``numpy.linalg.eigvals`` on the
    stack and :func:`idapbc_cli.analysis.figures.spectral_figures`.  A global stage
    (scipy's ``differential_evolution``, ``vectorized=True``, a fixed seed) is
    followed by Nelder-Mead from its best point: deterministic, so the same input
    gives the same design.  The best design is snapped to short decimals, written
    into a copy of the file and checked by :func:`idapbc_cli.analysis.check.check_system`
    (exactly where the numbers are rational); a design that check does not pass
    is never reported.  The time taken is reported and never used in a decision.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from decimal import Decimal
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from ..analysis.figures import spectral_figures
from ..analysis.robust import (
    Box,
    Design,
    LoopModel,
    box_option,
    box_points,
    box_texts,
    closed_loops,
    compile_loop,
    worst_decay_rate,
)
from ..base import present
from ..base.deadline import step
from ..base.errors import IdapbcError, UsageError
from ..base.exact import REL_TOL
from ..base.fmt import fmt_num
from ..base.naming import CLI, Naming
from ..base.reprs import short_repr
from ..model.system import MAX_GAIN, System

__all__ = [
    "KvForm",
    "TuneDesign",
    "TuneObjective",
    "TuneOptions",
    "TuneResult",
    "TuneRobust",
    "TUNE_SAMPLES",
    "TuneStatus",
    "parse_free",
    "tune_system",
    "tuned_text",
]

FloatArray = np.ndarray

#: The seed of the global stage (same input, same output).
SEED = 19
#: Interior Sobol points of the box in a robust tune by default (check's default is 1024).
TUNE_SAMPLES = 64
#: A feasible candidate with no equilibrium at some box point scores this (below PENALTY).
NO_EQUILIBRIUM = 1e20
#: Infeasible candidates score at least this (a finite penalty keeps Nelder-Mead's simplex finite).
PENALTY = 1e30
#: Admissible candidates above ``effort_max`` score ``EFFORT_PENALTY (1 + log(effort / effort_max))``
#: (graded, so the search is pushed back inside), those without an effort figure (no decay)
#: ``EFFORT_PENALTY (1e3 + ...)``: between NO_EQUILIBRIUM and PENALTY.
EFFORT_PENALTY = 1e24
#: The search holds the effort bound with this relative margin, so that check's own figure on
#: the written file (computed from the exact route's floats) does not cross it by rounding.
EFFORT_MARGIN = 5e-4


class TuneObjective(StrEnum):
    """What tune maximizes."""

    DECAY = "decay"  # sigma = -max Re
    DAMPING = "damping"  # zeta_min, subject to sigma >= sigma_min


class KvForm(StrEnum):
    """How Kv is parametrized."""

    SCALAR = "scalar"
    DIAGONAL = "diagonal"
    FULL = "full"


class TuneStatus(StrEnum):
    """The outcome of a tuning run."""

    TUNED = "tuned"  # a design check passes
    NOT_FOUND = "not-found"  # no candidate within the bounds passes


@dataclass(frozen=True)
class TuneOptions:
    """The choices of ``idapbc tune`` (see the CLI's help).

    Attributes
    ----------
    correct
        Tune the corrected law ``u - C (q - q_d)`` (minimum-norm C unless the file gives one).
    free_correction
        Also search the C's that keep ``J_C`` symmetric (implies ``correct``).
    kv_form
        Scalar, diagonal or full Kv.
    free
        ``(name, lo, hi)`` per free parameter of the file.
    k_max, k_min
        Bounds of every gain (None: 100 times the starting gains; ``k_max * 1e-6``
        where (8) gives no positive bound).
    kv_min, kv_max
        Bounds of Kv's eigenvalues (entries for scalar and diagonal forms).
    c_max
        Bound of each correction coordinate ``|z_j|`` along unit-norm directions (None:
        ``10 max(1, |C_0|_F, sqrt(k_max max |alpha_ij|))``).
    margin
        Gains satisfy (8) at ``k / (1 + margin)``.
    objective, sigma_min
        ``decay``, or ``damping`` with the floor ``sigma_min`` (None: the starting design's sigma).
    popsize, maxiter, local_maxfev
        Effort of the global and the local stage.
    digits
        Significant digits of the snapped design (more are tried when it fails).
    box
        With a non-empty box, the objective is the worst decay rate over its vertices
        and ``box.samples`` Sobol points (:func:`idapbc_cli.analysis.robust.box_points`,
        the points ``check --perturb`` judges); ``TUNE_SAMPLES`` by default in the CLI.
    naming
        How messages name the options (:mod:`idapbc_cli.base.naming`; ``ip.tune`` passes ``API``).
    effort_max
        Bound on the tuned design's effort: the peak ``|u - u*|`` per unit initial offset
        (:mod:`idapbc_cli.analysis.effort`, the largest over inputs and coordinates, the figure
        check prints), a constraint of the search (None: no bound).
    """

    correct: bool = False
    free_correction: bool = False
    kv_form: KvForm = KvForm.SCALAR
    free: tuple[tuple[str, float, float], ...] = ()
    k_max: float | None = None
    k_min: float | None = None
    kv_min: float = 0.01
    kv_max: float = 100.0
    c_max: float | None = None
    margin: float = 1e-3
    objective: TuneObjective = TuneObjective.DECAY
    sigma_min: float | None = None
    popsize: int = 20
    maxiter: int = 120
    local_maxfev: int = 600
    digits: int = 4
    set: Mapping[str, str] = field(default_factory=dict)
    #: The uncertainty box (``--perturb`` / ``--actuator-gain``): maximize the worst-case decay rate over it.
    box: Box | None = None
    #: How messages name the options: the CLI's (``--k-max``) or the API's keywords (``k_max``).
    naming: Naming = CLI
    #: Bound on the peak |u - u*| per unit initial offset (max over inputs and coordinates); None: none.
    effort_max: float | None = None


@dataclass(frozen=True)
class TuneDesign:
    """One design and its figures.

    Attributes
    ----------
    gains, Kv, C, params
        Gain values, Kv (m x m), the correction C (m x n; None: the paper's law)
        and the free parameters' values.
    sigma, time_constant, settling, zeta_min, omega_at_zeta_min
        :func:`idapbc_cli.analysis.figures.spectral_figures` of the linearization.
    K_norm
        ``|K|``, the largest singular value of the equivalent linear feedback in
        (q, qdot) (:mod:`idapbc_cli.analysis.performance`): the start's from the
        sweep's evaluation, the tuned design's from the verifying check; None
        where it was not computed.
    text
        Exact decimal text of each value written to the file (tuned design only).
    effort
        The peak ``|u - u*|`` per unit initial offset, largest over inputs and coordinates
        (:mod:`idapbc_cli.analysis.effort`): the start's from the search's evaluation (the same
        core), the tuned design's from the verifying check; None where the loop does not decay.
    """

    gains: dict[str, float]
    Kv: tuple[tuple[float, ...], ...]
    C: tuple[tuple[float, ...], ...] | None
    params: dict[str, float]
    sigma: float
    time_constant: float
    settling: float
    zeta_min: float
    omega_at_zeta_min: float
    text: dict[str, Any] | None = None
    K_norm: float | None = None
    effort: float | None = None

    def __repr__(self) -> str:
        return short_repr("TuneDesign", [
            ("gains", self.gains), ("Kv", self.Kv), ("sigma", self.sigma), ("zeta_min", self.zeta_min),
            ("params", self.params or None),
        ])

    def as_dict(self) -> dict[str, Any]:
        """JSON form (non-finite numbers as null)."""

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "gains": {k: num(v) for k, v in self.gains.items()},
            "Kv": [[num(x) for x in row] for row in self.Kv],
            "C": None if self.C is None else [[num(x) for x in row] for row in self.C],
            "params": {k: num(v) for k, v in self.params.items()},
            "sigma": num(self.sigma),
            "time_constant": num(self.time_constant),
            "settling": num(self.settling),
            "zeta_min": num(self.zeta_min),
            "omega_at_zeta_min": num(self.omega_at_zeta_min),
            "K_norm": None if self.K_norm is None else num(self.K_norm),
            "effort": None if self.effort is None else num(self.effort),
        }


@dataclass(frozen=True)
class TuneRobust:
    """The worst case over the uncertainty box of a robust tune (docs/method.md, "Tuning").

    Attributes
    ----------
    box
        The ranges as given.
    points, vertices
        Box points evaluated (vertices first, then the Sobol interior: check's points).
    worst_sigma, worst_max_re
        The worst decay rate over the points of the reported design (``-worst_max_re``;
        ``-inf``: some point has no equilibrium near q_d), and where it occurs.
    worst_at
        Parameter and actuator values of the worst point.
    nominal_sigma
        The same design's decay rate on the nominal plant.
    start_worst_sigma
        The starting design's worst decay rate (None without a starting design).
    hurwitz
        Every point is hurwitz (sampling is not a proof).
    check_verdict, check_worst_max_re
        check's robust verdict (``pass``/``fail``) and worst max Re on the written file
        over the same box (None when check was not reached).
    """

    box: tuple[str, ...]
    points: int
    vertices: int
    worst_sigma: float
    worst_max_re: float
    worst_at: dict[str, float]
    nominal_sigma: float
    start_worst_sigma: float | None
    hurwitz: bool
    check_verdict: str | None = None
    check_worst_max_re: float | None = None
    #: The design judged (with a status not-found, the best design found, which is not written).
    design: TuneDesign | None = None

    def __repr__(self) -> str:
        """``TuneRobust(worst_sigma=..., nominal_sigma=..., ...)``, at most 200 characters
        (the dataclass's spelled out the design and the box: 375 for a one-range box)."""
        return short_repr("TuneRobust", [
            ("worst_sigma", self.worst_sigma), ("nominal_sigma", self.nominal_sigma),
            ("hurwitz", self.hurwitz), ("check_verdict", self.check_verdict),
            ("points", self.points), ("box", ", ".join(self.box)),
        ])  # fmt: skip

    def as_dict(self) -> dict[str, Any]:
        """JSON form (non-finite numbers as null)."""

        def num(x: float | None) -> float | None:
            return float(x) if x is not None and math.isfinite(x) else None

        return {
            "box": list(self.box), "points": self.points, "vertices": self.vertices,
            "worst_sigma": num(self.worst_sigma), "worst_max_re": num(self.worst_max_re),
            "worst_at": dict(self.worst_at), "nominal_sigma": num(self.nominal_sigma),
            "start_worst_sigma": num(self.start_worst_sigma), "hurwitz": self.hurwitz,
            "check_verdict": self.check_verdict, "check_worst_max_re": num(self.check_worst_max_re),
            "design": None if self.design is None else self.design.as_dict(),
        }


@dataclass(frozen=True)
class TuneResult:
    """The result of ``idapbc tune``: the starting and the tuned design, verified by check.

    Attributes
    ----------
    path, system
        The file and the system's name.
    status
        TUNED (check passes the tuned design) or NOT_FOUND.
    objective
        What was maximized.
    variables
        Names of the search coordinates (``log k``, ``log Kv``, ``z1``, parameters).
    bounds
        Gain name -> ``(low, high)`` of the search, and ``Kv`` -> ``(kv_min, kv_max)``.
    start
        The starting design (the file's gains, or check's probe, and Kv), or None
        when its linearization could not be built.
    tuned
        The verified design (None unless TUNED).
    verdict, reason, max_re
        check's verdict and reason code on the tuned file, and its largest real
        part (50 digits or exact).
    evaluations, global_evaluations, local_evaluations
        Candidates evaluated (each one A_cl and its eigenvalues).
    seconds
        Wall time of the search and the verification (reported only).
    corrected
        Whether the corrected law was tuned.
    yaml
        The tuned file's text (``-o``); None unless TUNED.
    message
        One sentence on the outcome.
    """

    path: str
    system: str
    status: TuneStatus
    objective: TuneObjective
    variables: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    start: TuneDesign | None
    tuned: TuneDesign | None
    verdict: str | None
    reason: str | None
    max_re: float | None
    evaluations: int
    global_evaluations: int
    local_evaluations: int
    seconds: float
    corrected: bool
    yaml: str | None
    message: str
    kv_form: KvForm = KvForm.SCALAR
    free_correction: bool = False
    #: The worst case over the box of a robust tune (None without a box).
    robust: TuneRobust | None = None
    #: The bound on the effort (None: no bound).
    effort_max: float | None = None
    #: check's effort figure on the written file (largest peak |u - u*| per unit offset; None: not reached).
    check_effort: float | None = None

    def as_dict(self) -> dict[str, Any]:
        """The ``idapbc.tune/1`` document."""
        return {
            "schema": "idapbc.tune/1",
            "file": self.path,
            "system": self.system,
            "status": self.status.value,
            "objective": self.objective.value,
            "corrected": self.corrected,
            "kv_form": self.kv_form.value,
            "free_correction": self.free_correction,
            "variables": list(self.variables),
            "bounds": {k: [float(a), float(b)] for k, (a, b) in self.bounds.items()},
            "start": None if self.start is None else self.start.as_dict(),
            "tuned": None if self.tuned is None else self.tuned.as_dict(),
            "effort_max": self.effort_max,
            "verification": {
                "verdict": self.verdict, "reason": self.reason, "max_re": self.max_re,
                "effort": self.check_effort,
                "effort_within": None if self.effort_max is None or self.check_effort is None
                else bool(self.check_effort <= self.effort_max),
            },
            "evaluations": {
                "total": self.evaluations, "global": self.global_evaluations, "local": self.local_evaluations,
            },
            "robust": None if self.robust is None else self.robust.as_dict(),
            "seconds": round(self.seconds, 3),
            "message": self.message,
        }

    def __repr__(self) -> str:
        tuned = self.tuned
        return short_repr("TuneResult", [
            ("status", self.status), ("objective", self.objective),
            ("sigma", None if tuned is None else tuned.sigma),
            ("start_sigma", None if self.start is None else self.start.sigma),
            ("zeta_min", None if tuned is None else tuned.zeta_min),
            ("gains", None if tuned is None else tuned.gains), ("evaluations", self.evaluations),
        ], lead=self.system)

    def __str__(self) -> str:
        return present.text(self)  # the text report (idapbc_cli.output.render_tune)

    def _repr_markdown_(self) -> str:
        return present.markdown(self)  # Jupyter's markdown (idapbc_cli.output.render_tune)


# ---------------------------------------------------------------------------
# Options
# ---------------------------------------------------------------------------


def parse_free(items: Sequence[str], label: str = "--free") -> tuple[tuple[str, float, float], ...]:
    """``NAME=LO:HI`` texts as ``(name, lo, hi)`` with finite ``lo < hi``.

    Raises
    ------
    UsageError
        For malformed text, non-finite bounds, ``lo >= hi`` or a name given twice.
    """
    out: list[tuple[str, float, float]] = []
    for text in items:
        name, sep, rest = text.partition("=")
        lo_t, sep2, hi_t = rest.partition(":")
        name = name.strip()
        if not sep or not sep2 or not name:
            raise UsageError(f"{label} {text}: expected NAME=LO:HI")
        try:
            lo, hi = float(lo_t), float(hi_t)
        except ValueError:
            raise UsageError(f"{label} {text}: LO and HI must be numbers") from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
            raise UsageError(f"{label} {text}: expected finite numbers LO < HI")
        if any(nm == name for nm, _, _ in out):
            raise UsageError(f"{label} {text}: '{name}' is given twice")
        out.append((name, lo, hi))
    return tuple(out)


def _check_options(opts: TuneOptions) -> None:
    name = opts.naming

    def positive(key: str, v: float | None) -> None:
        if v is None:
            return
        if not (math.isfinite(v) and 0 < v <= MAX_GAIN):
            raise UsageError(f"{name.value(key, v)}: expected a positive number at most {MAX_GAIN:.0e}")

    positive("k_max", opts.k_max)
    positive("k_min", opts.k_min)
    positive("kv_min", opts.kv_min)
    positive("kv_max", opts.kv_max)
    positive("c_max", opts.c_max)
    e_max = opts.effort_max
    if e_max is not None and (isinstance(e_max, bool) or not isinstance(e_max, int | float)
                              or not (math.isfinite(e_max) and e_max > 0)):
        raise UsageError(f"{name.value('effort_max', opts.effort_max)}: expected a positive finite number")
    if opts.kv_min >= opts.kv_max:
        raise UsageError(f"{name.value('kv_min', opts.kv_min)} must be below {name.value('kv_max', opts.kv_max)}")
    if opts.k_min is not None and opts.k_max is not None and opts.k_min >= opts.k_max:
        raise UsageError(f"{name.value('k_min', opts.k_min)} must be below {name.value('k_max', opts.k_max)}")
    if not (math.isfinite(opts.margin) and 0 <= opts.margin <= 10):
        raise UsageError(f"{name.value('margin', opts.margin)}: expected a number in [0, 10]")
    if opts.sigma_min is not None and not (math.isfinite(opts.sigma_min) and opts.sigma_min > 0):
        raise UsageError(f"{name.value('sigma_min', opts.sigma_min)}: expected a positive number")
    if not 1 <= opts.popsize <= 1000 or not 1 <= opts.maxiter <= 100000 or not 0 <= opts.local_maxfev <= 10**6:
        raise UsageError(f"{name('popsize')}, {name('maxiter')}, {name('local_maxfev')}: out of range")
    if not 2 <= opts.digits <= 12:
        raise UsageError(f"{name.value('digits', opts.digits)}: expected 2 to 12")
    if opts.free and opts.free_correction:
        raise UsageError(f"{name('free')} and {name('free_correction')} cannot be combined (yet): tune one, then the other")
    if opts.box is not None and not opts.box.empty:
        box = f"{name('perturb')} / {name('actuator_gain')}"
        if opts.free:
            raise UsageError(f"{box} and {name('free')} cannot be combined (yet): the box is"
                             " relative to the file's parameters")
        if opts.objective is not TuneObjective.DECAY:
            raise UsageError(f"{box} tune the worst-case decay rate: use {name.value('objective', 'decay')}")


# ---------------------------------------------------------------------------
# The search problem: a box in search coordinates, evaluated on stacks
# ---------------------------------------------------------------------------


@dataclass
class _Problem:
    """Everything one vectorized evaluation needs (float arrays at q_d)."""

    model: Any
    gains: tuple[str, ...]
    n: int
    m: int
    blocks: dict[str, FloatArray]  # (1, r, c) when no parameter is free
    kv_form: KvForm
    free: tuple[tuple[str, float, float], ...]
    C0: FloatArray | None  # (m, n) fixed correction, or None
    basis: FloatArray | None  # (d, m, n) free correction directions (unit Frobenius)
    lo: FloatArray
    hi: FloatArray
    names: tuple[str, ...]
    margin: float
    kv_min: float
    kv_max: float
    objective: TuneObjective
    sigma_floor: float
    count: int = 0
    #: Robust objective: the loop model, the box points (theta, lam) and the column order of the gains.
    robust: tuple[LoopModel, FloatArray, FloatArray, tuple[int, ...]] | None = None
    #: The bound on the effort (None: no bound), held with EFFORT_MARGIN.
    effort_max: float | None = None

    # -- layout of the search vector ---------------------------------------------------
    @property
    def n_kv(self) -> int:
        m = self.m
        return {KvForm.SCALAR: 1, KvForm.DIAGONAL: m, KvForm.FULL: m * (m + 1) // 2}[self.kv_form]

    @property
    def n_c(self) -> int:
        return 0 if self.basis is None else int(self.basis.shape[0])

    def split(self, X: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        g, kv, c = len(self.gains), self.n_kv, self.n_c
        return X[:, :g], X[:, g : g + kv], X[:, g + kv : g + kv + c], X[:, g + kv + c :]

    def kv_matrix(self, x: FloatArray) -> FloatArray:
        """Kv stack (N, m, m) from its search coordinates."""
        N, m = x.shape[0], self.m
        if self.kv_form is KvForm.SCALAR:
            return np.exp(x[:, 0])[:, None, None] * np.eye(m)[None]
        if self.kv_form is KvForm.DIAGONAL:
            out = np.zeros((N, m, m))
            idx = np.arange(m)
            out[:, idx, idx] = np.exp(x)
            return out
        L = np.zeros((N, m, m))
        j = 0
        for r in range(m):
            for c in range(r + 1):
                L[:, r, c] = np.exp(x[:, j]) if r == c else x[:, j]
                j += 1
        return L @ np.swapaxes(L, 1, 2)

    def design_blocks(self, xp: FloatArray) -> dict[str, FloatArray]:
        """The prepared blocks at the candidates' parameter values (N rows)."""
        N = xp.shape[0]
        if not self.free:
            return {k: np.broadcast_to(v, (N, *v.shape[1:])) for k, v in self.blocks.items()}
        values = {nm: xp[:, j] for j, (nm, _, _) in enumerate(self.free)}
        E = self.model.entries(values, N)
        return dict(self.model.blocks(E))

    def evaluate(self, X: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Scores (lower is better), sigma, zeta_min and feasibility (of (8) and the model) of candidates X (N, d)."""
        score, sigma, zeta, ok, _ = self.evaluate_effort(X)
        return score, sigma, zeta, ok

    def evaluate_effort(
        self, X: FloatArray, *, with_effort: bool = False
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """:meth:`evaluate`, and the effort of each candidate (NaN where not computed).

        With ``effort_max``, the effort (:func:`idapbc_cli.analysis.effort.peak_input_per_offset`,
        the core check uses, on the stack of ``(A_cl, K_qp)`` of the admissible decaying rows;
        largest over inputs and coordinates) is a constraint: a row above
        ``effort_max (1 - EFFORT_MARGIN)`` or without a figure scores in the EFFORT_PENALTY tier.
        ``with_effort`` computes the full figure, also without a bound (a design's reported effort).
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        N = X.shape[0]
        self.count += N
        xg, xkv, xc, xp = self.split(X)
        blk = self.design_blocks(xp)
        ok = np.ones(N, dtype=bool)
        if self.free:
            from ..sweeps.evaluate import model_checks_pass

            ok &= model_checks_pass(self.model, blk)
            E = np.concatenate([np.asarray(v).reshape(N, -1) for v in blk.values()], axis=1)
            ok &= np.isfinite(E).all(axis=1)
            if not ok.all():
                # Candidates that fail a model check (a singular M_d, ...) are scored infeasible;
                # their rows get the starting design's blocks so that no solve meets a singular matrix.
                bad = ~ok
                blk = {key: np.array(v) for key, v in blk.items()}
                for key, v in blk.items():
                    v[bad] = self.blocks[key][0]
        k = np.exp(xg)
        Kv = self.kv_matrix(xkv)
        if self.kv_form is KvForm.FULL:
            ev_kv = np.linalg.eigvalsh(Kv)
            ok &= (ev_kv[:, 0] >= self.kv_min * (1 - 1e-12)) & (ev_kv[:, -1] <= self.kv_max * (1 + 1e-12))
        M, Md, G, Gp, Jg = (np.asarray(blk[key], dtype=float) for key in ("M", "Md", "G", "Gp", "Jg"))
        C, beta, exists = self.correction(blk, xc, N)
        ok &= exists
        H = np.zeros((N, self.n, self.n))
        for i, g in enumerate(self.gains):
            H = H + k[:, i, None, None] * np.asarray(blk[f"alpha:{g}"], dtype=float)
        with np.errstate(all="ignore"):
            ev8 = _eigvalsh(H / (1 + self.margin) + beta)
            scale = np.max(np.abs(ev8), axis=1)
            ok &= ev8[:, 0] > REL_TOL * np.where(scale > 0, scale, 1.0)
        J2 = np.asarray(blk["J2"], dtype=float) if "J2" in blk else None
        from ..analysis.acl import closed_loop_matrix

        with np.errstate(all="ignore"):
            A = closed_loop_matrix(M, Md, G, Gp, Jg, H, Kv, J2=J2, C=C)
        finite = np.isfinite(A.reshape(N, -1)).all(axis=1)
        ok &= finite
        A = np.where(ok[:, None, None], A, 0.0)
        ev = np.linalg.eigvals(A)
        fig = spectral_figures(ev)
        sigma = np.where(ok, fig.sigma, -np.inf)
        zeta = np.where(ok, fig.zeta_min, -np.inf)
        if self.robust is not None:
            wsig = self.worst_sigma(k, Kv, C, ok)
            score = np.where(ok, np.where(np.isfinite(wsig), -wsig, NO_EQUILIBRIUM),
                             PENALTY * (2 - ev8[:, 0] / np.where(scale > 0, scale, 1.0)))
        elif self.objective is TuneObjective.DECAY:
            score = np.where(ok, -fig.sigma, PENALTY * (2 - ev8[:, 0] / np.where(scale > 0, scale, 1.0)))
        else:
            floor_ok = ok & (fig.sigma >= self.sigma_floor)
            short = (self.sigma_floor - fig.sigma) / self.sigma_floor
            score = np.where(floor_ok, -fig.zeta_min, np.where(ok, 2.0 + short, PENALTY))
        effort = np.full(N, np.nan)
        if self.effort_max is not None or with_effort:
            effort, over = self.effort_of(A, blk, H, J2, Kv, C, fig.sigma, ok & (fig.sigma > 0), full=with_effort)
            score = np.where(ok & np.isfinite(over), np.maximum(score, over), score)
        score = np.where(np.isfinite(score), score, PENALTY * 3)
        return score, sigma, zeta, ok, effort

    def effort_of(
        self, A: FloatArray, blk: Mapping[str, FloatArray], H: FloatArray, J2: FloatArray | None, Kv: FloatArray,
        C: FloatArray | None, sigma: FloatArray, rows: np.ndarray, *, full: bool = False,
    ) -> tuple[FloatArray, FloatArray]:
        """The effort of the ``rows`` (NaN elsewhere), and the penalty of each row that breaks the
        bound (NaN where it holds): graded by ``log(effort / effort_max)`` above it, and by max Re
        where there is no figure (no decay, or a response beyond float64).  Above the bound the
        effort may be the core's lower bound (its ``stop_above``: the response is followed only
        until it breaks the bound) unless ``full``: a design's reported effort comes from
        :func:`_eval_figs` (full) or check, never from a row of the search that broke the bound."""
        from ..analysis.effort import peak_input_per_offset
        from ..analysis.performance import feedback_matrix

        N = A.shape[0]
        effort = np.full(N, np.nan)
        idx = np.flatnonzero(rows)
        if idx.size:
            M, Md, G, P = (np.asarray(blk[key], dtype=float)[idx] for key in ("M", "Md", "G", "P"))
            with np.errstate(all="ignore"):
                K_qp = feedback_matrix(M, Md, G, H[idx], P, Kv[idx], J2=None if J2 is None else J2[idx],
                                       C=None if C is None else C[idx])
            stop = None if self.effort_max is None or full else self.effort_max * (1 - EFFORT_MARGIN)
            peak = peak_input_per_offset(A[idx], K_qp, stop_above=stop)[0]
            effort[idx] = np.max(peak.reshape(idx.size, -1), axis=1)  # NaN stays NaN (no figure)
        if self.effort_max is None:
            return effort, np.full(N, np.nan)
        bound = self.effort_max * (1 - EFFORT_MARGIN)
        with np.errstate(all="ignore"):
            max_re = -np.asarray(sigma, dtype=float)
            over = np.where(
                np.isfinite(effort),
                np.where(effort > bound, EFFORT_PENALTY * (1 + np.log(effort / bound)), np.nan),
                EFFORT_PENALTY * (1e3 + max_re / (1 + np.abs(max_re))),
            )
        return effort, over

    def worst_sigma(self, k: FloatArray, Kv: FloatArray, C: FloatArray | None, ok: np.ndarray) -> FloatArray:
        """The worst decay rate over the box points of the rows ``ok`` (``-inf`` elsewhere), in one stack."""
        assert self.robust is not None
        loop, theta, lam, order = self.robust
        out = np.full(k.shape[0], -np.inf)
        idx = np.flatnonzero(ok)
        if idx.size:
            Cd = np.zeros((idx.size, self.m, self.n)) if C is None else np.array(C[idx], dtype=float)
            design = Design(np.array(k[idx][:, list(order)], dtype=float), np.array(Kv[idx], dtype=float), Cd)
            out[idx] = worst_decay_rate(loop, design, theta, lam)[0]
        return out

    def correction(
        self, blk: Mapping[str, FloatArray], xc: FloatArray, N: int
    ) -> tuple[FloatArray | None, FloatArray, np.ndarray]:
        """C per candidate, the beta the admissible set uses (beta_C when corrected), and
        where the correction exists (a minimum-norm C per candidate with ``--free``)."""
        everywhere = np.ones(N, dtype=bool)
        if self.C0 is None and not (self.free and self.model.corrected):
            return None, np.asarray(blk["beta"], dtype=float), everywhere
        M, Md, G = (np.asarray(blk[key], dtype=float) for key in ("M", "Md", "G"))
        if self.free and "C" not in blk:
            from ..analysis.correction import batched_correction

            with np.errstate(all="ignore"):
                bc = batched_correction(M, Md, G, np.asarray(blk["Gp"]), np.asarray(blk["Jg"]))
            return bc.C, bc.beta, np.asarray(bc.exists, dtype=bool)
        C0 = np.asarray(blk["C"], dtype=float) if "C" in blk and self.free else self.C0
        assert C0 is not None
        C = np.broadcast_to(C0, (N, self.m, self.n)).copy()
        if self.basis is not None:
            C = C + np.einsum("nj,jab->nab", xc, self.basis)
        with np.errstate(all="ignore"):
            P = M @ np.linalg.solve(Md, G)
            JC = np.asarray(blk["J"], dtype=float) + P @ C
        return C, (JC + np.swapaxes(JC, 1, 2)) / 2, everywhere


def _eigvalsh(X: FloatArray) -> FloatArray:
    from ..analysis import numeric as num

    return np.asarray(num.eigvalsh(np.ascontiguousarray(X)))


# ---------------------------------------------------------------------------
# The search
# ---------------------------------------------------------------------------


def _search(pb: _Problem, x0: FloatArray | None, opts: TuneOptions) -> tuple[FloatArray, int, int]:
    """Differential evolution (vectorized, seeded), then Nelder-Mead from its best point."""
    from scipy.optimize import Bounds, differential_evolution, minimize

    d = len(pb.lo)
    bounds = Bounds(pb.lo, pb.hi)

    def batch(xT: FloatArray) -> FloatArray:
        step("tune: global search")
        X = np.asarray(xT, dtype=float).T if np.ndim(xT) == 2 else np.asarray(xT, dtype=float)[None]
        return pb.evaluate(X)[0]

    if x0 is not None:
        x0 = np.clip(x0, pb.lo, pb.hi)
    before = pb.count
    de = differential_evolution(
        batch, bounds, seed=SEED, vectorized=True, updating="deferred", polish=False,
        popsize=opts.popsize, maxiter=opts.maxiter, tol=1e-8, atol=0.0, init="sobol", x0=x0,
    )
    n_global = pb.count - before
    best = np.asarray(de.x, dtype=float)
    fbest = float(pb.evaluate(best[None])[0][0])
    before = pb.count
    if opts.local_maxfev and d:

        def one(x: FloatArray) -> float:
            step("tune: local refinement")
            return float(pb.evaluate(np.asarray(x, dtype=float)[None])[0][0])

        span = pb.hi - pb.lo
        simplex = np.vstack([best] + [np.clip(best + 0.05 * span[j] * np.eye(d)[j], pb.lo, pb.hi)
                                      if best[j] + 0.05 * span[j] <= pb.hi[j]
                                      else best - 0.05 * span[j] * np.eye(d)[j] for j in range(d)])
        res = minimize(
            one, best, method="Nelder-Mead", bounds=bounds,
            options={"maxfev": opts.local_maxfev, "xatol": 1e-7, "fatol": 1e-10 * max(1.0, abs(fbest)),
                     "initial_simplex": simplex, "adaptive": d > 2},
        )
        if float(res.fun) < fbest:
            best = np.asarray(res.x, dtype=float)
    return best, n_global, pb.count - before


def _staged_search(
    pb: _Problem, x0: FloatArray | None, opts: TuneOptions
) -> tuple[FloatArray, FloatArray | None, int, int]:
    """The search in stages, each started at the optimum of the smaller one it contains.

    With free correction directions, the problem with C fixed is solved first (the
    search without ``--free-correction``: the same seed and box), and z = 0 embeds its
    optimum; with a diagonal or full Kv, the scalar Kv first (``c I`` is ``L = sqrt(c) I``).
    Differential evolution keeps its best member and starts with ``x0``, so a larger
    problem never ends worse than the smaller one.  Returns the best point, the best
    point of the largest proper stage (None without stages), and the global and local
    evaluation counts.
    """
    g = len(pb.gains)
    if pb.basis is not None:
        a, b = g + pb.n_kv, g + pb.n_kv + pb.n_c
        sub = replace(pb, basis=None, lo=np.delete(pb.lo, np.s_[a:b]), hi=np.delete(pb.hi, np.s_[a:b]), count=0)
        bs, _, ng, nl = _staged_search(sub, None if x0 is None else np.delete(x0, np.s_[a:b]), opts)
        start = np.insert(bs, a, np.zeros(pb.n_c))
    elif pb.kv_form is not KvForm.SCALAR:
        a, b = g, g + pb.n_kv
        lo_kv, hi_kv = math.log(pb.kv_min), math.log(pb.kv_max)
        sub = replace(pb, kv_form=KvForm.SCALAR, lo=np.concatenate([pb.lo[:a], [lo_kv], pb.lo[b:]]),
                      hi=np.concatenate([pb.hi[:a], [hi_kv], pb.hi[b:]]), count=0)
        x_sub = None
        if x0 is not None:
            Kv0 = pb.kv_matrix(x0[None, a:b])[0]
            x_sub = np.concatenate([x0[:a], [math.log(max(float(np.mean(np.diag(Kv0))), 1e-300))], x0[b:]])
        bs, _, ng, nl = _staged_search(sub, x_sub, opts)
        c = float(bs[a])
        m = pb.m
        if pb.kv_form is KvForm.DIAGONAL:
            kv = [c] * m
        else:
            kv = [0.5 * c if r == cc else 0.0 for r in range(m) for cc in range(r + 1)]
        start = np.concatenate([bs[:a], kv, bs[a + 1 :]])
    else:
        best, ng, nl = _search(pb, x0, opts)
        return best, None, ng, nl
    best, ng2, nl2 = _search(pb, start, opts)
    return best, start, ng + ng2, nl + nl2


# ---------------------------------------------------------------------------
# Snapping to short decimals
# ---------------------------------------------------------------------------


def short_decimal(x: float, digits: int) -> str:
    """``x`` rounded to ``digits`` significant digits, as plain decimal text (exact in the file)."""
    if x == 0 or not math.isfinite(x):
        return "0"
    text = format(Decimal(f"{x:.{digits - 1}e}").normalize(), "f")
    return text[:-2] if text.endswith(".0") else text


def _rat(text: str) -> sp.Rational:
    return sp.Rational(text)


# ---------------------------------------------------------------------------
# Writing the tuned file
# ---------------------------------------------------------------------------


def _last_line(node: Any) -> int:
    end = node.end_mark
    return end.line - 1 if end.column == 0 else end.line


def tuned_text(
    text: str,
    path: str,
    *,
    gains: Mapping[str, str],
    Kv: Sequence[Sequence[str]],
    correction: str | Sequence[Sequence[str]] | None,
    params: Mapping[str, str],
) -> str:
    """The system-file ``text`` with its ``gains``, ``Kv``, ``correction`` and parameter values set.

    Only the lines of those keys are replaced (new keys are appended at the end), and a
    parameter's value is replaced in place (its comment stays); every other byte
    stays.  The result is read back with ruamel.yaml's round-trip loader and compared
    with the original document with these values set; a mismatch is an error.

    Parameters
    ----------
    text, path
        The file's text and name (errors).
    gains, Kv, correction, params
        Exact value texts: gain -> text, Kv rows, ``"min-norm"`` or C rows (None:
        leave the key as it is), parameter -> text.

    Returns
    -------
    str
    """
    import yaml
    from ruamel.yaml import YAML

    from ..sweeps.writers import line_ending

    root = yaml.compose(text, Loader=yaml.SafeLoader)
    if not isinstance(root, yaml.MappingNode) or root.flow_style:
        raise UsageError(f"{path}: cannot write the tuned file: the top level is not a block mapping")
    eol = line_ending(text)
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith(("\n", "\r")):
        lines[-1] += eol
    keys = {k.value: (k, v) for k, v in root.value if isinstance(k, yaml.ScalarNode)}

    def q(s: str) -> str:
        return json.dumps(s)

    blocks: dict[str, str] = {
        "gains": "gains: {" + ", ".join(f"{g}: {q(v)}" for g, v in gains.items()) + "}",
        "Kv": "Kv: [" + ", ".join("[" + ", ".join(q(x) for x in row) + "]" for row in Kv) + "]",
    }
    if correction is not None:
        blocks["correction"] = (
            f"correction: {correction}" if isinstance(correction, str)
            else "correction: [" + ", ".join("[" + ", ".join(q(x) for x in row) + "]" for row in correction) + "]"
        )
    # -- parameter values in place (one line each, right to left on a line) ---------------
    edits: list[tuple[int, int, int, str]] = []
    if params:
        pnode = keys.get("parameters")
        if pnode is None or not isinstance(pnode[1], yaml.MappingNode):
            raise UsageError(f"{path}: cannot set parameters: no 'parameters' mapping")
        found = {k.value: v for k, v in pnode[1].value if isinstance(k, yaml.ScalarNode)}
        for name, val in params.items():
            v = found.get(name)
            if not isinstance(v, yaml.ScalarNode) or v.start_mark.line != v.end_mark.line:
                raise UsageError(f"{path}: cannot set parameter '{name}': its value is not a one-line scalar")
            edits.append((v.start_mark.line, v.start_mark.column, v.end_mark.column, q(val)))
    for line, c0, c1, new in sorted(edits, reverse=True):
        s = lines[line]
        lines[line] = s[:c0] + new + s[c1:]
    # -- top-level keys: replace their lines, or append -----------------------------------
    spans = []
    for key in blocks:
        if key in keys:
            k, v = keys[key]
            last = _last_line(v)
            # A comment after the value on its last line stays (e.g. "gains: {...}  # why").
            tail = lines[last][v.end_mark.column :] if v.end_mark.line == last else ""
            comment = tail.rstrip("\r\n") if tail.lstrip().startswith("#") else ""
            spans.append((k.start_mark.line, last + 1, key, comment))
    for start, stop, key, comment in sorted(spans, reverse=True):
        lines[start:stop] = [blocks[key] + comment + eol]
    for key, block in blocks.items():
        if key not in keys:
            lines.append(block + eol)
    new = "".join(lines)

    rt = YAML(typ="rt")
    try:
        before = rt.load(text)
        after = rt.load(new)
    except Exception as exc:  # noqa: BLE001 - ruamel's errors have no common base worth naming
        raise IdapbcError(f"{path}: the tuned file could not be read back with ruamel.yaml: {exc}") from None
    expected = json.loads(json.dumps(before, default=str))
    expected["gains"] = dict(gains)
    expected["Kv"] = [list(r) for r in Kv]
    if correction is not None:
        expected["correction"] = correction if isinstance(correction, str) else [list(r) for r in correction]
    for name, val in params.items():
        expected["parameters"][name] = val
    got = json.loads(json.dumps(after, default=str))
    if got != expected:
        raise IdapbcError(f"{path}: internal error: the tuned file does not read back as expected")
    return new


# ---------------------------------------------------------------------------
# The whole run
# ---------------------------------------------------------------------------


def _design(
    pb: _Problem, x: FloatArray, fig: tuple[float, float, float, float, float], text: dict[str, Any] | None = None
) -> TuneDesign:
    xg, xkv, xc, xp = pb.split(x[None])
    Kv = pb.kv_matrix(xkv)[0]
    C = pb.correction(pb.design_blocks(xp), xc, 1)[0] if (pb.C0 is not None or pb.free) else None
    return TuneDesign(
        gains={g: float(np.exp(xg[0, i])) for i, g in enumerate(pb.gains)},
        Kv=tuple(tuple(float(v) for v in row) for row in Kv),
        C=None if C is None else tuple(tuple(float(v) for v in row) for row in C[0]),
        params={nm: float(xp[0, j]) for j, (nm, _, _) in enumerate(pb.free)},
        sigma=fig[0], time_constant=fig[1], settling=fig[2], zeta_min=fig[3], omega_at_zeta_min=fig[4],
        text=text,
    )


def _figs_of(ev: Sequence[complex]) -> tuple[float, float, float, float, float]:
    f = spectral_figures(np.asarray([list(ev)], dtype=complex))
    return (float(f.sigma[0]), float(f.time_constant[0]), float(f.settling[0]), float(f.zeta_min[0]),
            float(f.omega_at_zeta_min[0]))


def _eval_figs(
    pb: _Problem, x: FloatArray
) -> tuple[float, tuple[float, float, float, float, float], bool, float | None]:
    """Score, spectral figures, feasibility of (8) and effort (None: no figure) of one candidate."""
    score, _, _, ok, eff = pb.evaluate_effort(x[None], with_effort=True)
    effort = float(eff[0]) if math.isfinite(float(eff[0])) else None
    xg, xkv, xc, xp = pb.split(x[None])
    blk = pb.design_blocks(xp)
    from ..analysis.acl import closed_loop_matrix

    k = np.exp(xg)
    H = sum(k[:, i, None, None] * np.asarray(blk[f"alpha:{g}"]) for i, g in enumerate(pb.gains))
    C, _, _ = pb.correction(blk, xc, 1)
    M, Md, G, Gp, Jg = (np.asarray(blk[key], float) for key in ("M", "Md", "G", "Gp", "Jg"))
    J2 = np.asarray(blk["J2"], float) if "J2" in blk else None
    with np.errstate(all="ignore"):
        A = closed_loop_matrix(M, Md, G, Gp, Jg, np.asarray(H), pb.kv_matrix(xkv), J2=J2, C=C)
    if not np.isfinite(A).all():
        nan = math.nan
        return float(score[0]), (nan, nan, nan, nan, nan), False, None
    return float(score[0]), _figs_of(list(np.linalg.eigvals(A[0]))), bool(ok[0]), effort


def tune_system(system: System, opts: TuneOptions, *, file_text: str | None = None) -> TuneResult:
    """Tune a system read from a file; see the module docstring.

    Parameters
    ----------
    system
        Built from a file (its text is needed for the tuned copy and its check).
    opts
        The choices.
    file_text
        The file's text (default: read from ``system.spec.path``).

    Returns
    -------
    TuneResult

    Raises
    ------
    UsageError
        For invalid options, a system without a file, unknown ``free`` names, or
        a system whose model checks fail.
    """
    t0 = time.perf_counter()
    _check_options(opts)
    if opts.free_correction:
        opts = replace(opts, correct=True)
    spec = system.spec
    if not spec.M:
        raise UsageError("tune needs a system read from a file (it writes and checks a tuned copy)")
    if file_text is None:
        try:
            from ..sweeps.writers import read_text_as_is

            file_text = read_text_as_is(Path(spec.path), option="tune")
        except OSError as exc:  # pragma: no cover - read_text_as_is raises UsageError
            raise UsageError(f"{spec.path}: cannot read the file again: {exc.strerror}") from None
    params = [nm for nm, _, _ in spec.parameters]
    for nm, _, _ in opts.free:
        if nm not in params:
            raise UsageError(f"{opts.naming('free')} {nm}: unknown parameter (parameters: {', '.join(params) or '-'})")
        if nm in opts.set:
            raise UsageError(f"{opts.naming('free')} {nm}: '{nm}' is also fixed by {opts.naming('set')}")
    step("tune: model")
    from ..sweeps.evaluate import evaluate
    from ..sweeps.prepare import prepare

    free_names = [nm for nm, _, _ in opts.free]
    start_params = {}
    if opts.free:
        cur = {str(s): float(sp.N(v, 30)) for s, v in system.param_values.items()}
        for nm, a, b in opts.free:
            v = cur.get(nm, math.nan)
            start_params[nm] = v if a <= v <= b else (a + b) / 2
    model = prepare(
        spec, free_names, set_=dict(opts.set), linearize=True, correct=opts.correct,
        first_point=start_params or None, system=None if opts.free else system, naming=opts.naming,
    )
    if model.all_fail is not None:
        raise UsageError(f"{spec.path}: the model check '{model.all_fail}' fails: fix the design before tuning it")
    gains = model.gains
    n, m = model.n, model.m
    # -- the starting design, as check judges it (the sweep's one decision) ----------------
    cols = {c.name: c for c in evaluate(model, np.array([0], dtype=np.int64),
                                        {nm: np.array([v]) for nm, v in start_params.items()})}
    E = model.entries({nm: np.array([v]) for nm, v in start_params.items()}, 1)
    blocks = {k: np.array(v) for k, v in model.blocks(E).items()}
    if int(cols["feasible"].values[0]) != 1:
        raise UsageError(f"{spec.path}: condition (8) has no admissible gains here: nothing to tune")
    start_gain = {g: float(cols[f"probe_{g}"].values[0]) for g in gains}
    bound = {g: float(np.nan_to_num(cols[f"bound_{g}"].values[0], nan=0.0)) for g in gains}
    k_max = opts.k_max if opts.k_max is not None else 100.0 * max(start_gain.values())
    k_max = min(k_max, MAX_GAIN)
    lo_k: dict[str, float] = {}
    for g in gains:
        low = (1 + opts.margin) * bound[g] if bound[g] > 0 else (opts.k_min or k_max * 1e-6)
        if opts.k_min is not None:
            low = max(low, opts.k_min)
        if low >= k_max:
            raise UsageError(f"{opts.naming.value('k_max', fmt_num(k_max))}: below the admissible set of {g} (k > {fmt_num(bound[g])})")
        lo_k[g] = low
    # -- correction ------------------------------------------------------------------------
    C0: FloatArray | None = None
    basis: FloatArray | None = None
    basis_exact: tuple[sp.Matrix, ...] = ()
    corr_exact = None
    if model.corrected and not opts.free:
        if "C" in blocks:
            C0 = blocks["C"][0]
        else:
            from ..analysis.correction import batched_correction

            bc = batched_correction(blocks["M"], blocks["Md"], blocks["G"], blocks["Gp"], blocks["Jg"])
            if not bool(bc.exists[0]):
                raise UsageError(f"{spec.path}: no correction C makes J_C symmetric for this M_d: nothing to tune"
                                 " with --correct (run check --correct for the target M_d)")
            C0 = bc.C[0]
        if opts.free_correction:
            from ..analysis.condition import condition_matrices
            from ..analysis.correction import correction_for, symmetry_directions

            cm = condition_matrices(system)
            corr_exact = correction_for(system, cm, force=True, with_target=False)
            basis_exact = symmetry_directions(cm)
            if basis_exact:
                B = np.array([np.array(b.evalf(30).tolist(), dtype=float) for b in basis_exact])
                basis = B / np.linalg.norm(B.reshape(len(B), -1), axis=1)[:, None, None]
    # -- the box ----------------------------------------------------------------------------
    names: list[str] = [f"log {g}" for g in gains]
    lo: list[float] = [math.log(lo_k[g]) for g in gains]
    hi: list[float] = [math.log(k_max)] * len(gains)
    if opts.kv_form is KvForm.FULL:
        for r in range(m):
            for c in range(r + 1):
                if r == c:
                    names.append(f"log L{r + 1}{c + 1}")
                    lo.append(0.5 * math.log(opts.kv_min))
                    hi.append(0.5 * math.log(opts.kv_max))
                else:
                    names.append(f"L{r + 1}{c + 1}")
                    lo.append(-math.sqrt(opts.kv_max))
                    hi.append(math.sqrt(opts.kv_max))
    else:
        count = 1 if opts.kv_form is KvForm.SCALAR else m
        names += ["log Kv"] if count == 1 else [f"log Kv{i + 1}" for i in range(m)]
        lo += [math.log(opts.kv_min)] * count
        hi += [math.log(opts.kv_max)] * count
    if basis is not None:
        assert C0 is not None
        stiff = max(abs(a) for g in gains for a in (k_max * blocks[f"alpha:{g}"][0]).ravel())
        c_max = opts.c_max if opts.c_max is not None else 10 * max(1.0, float(np.linalg.norm(C0)), math.sqrt(stiff))
        for j in range(basis.shape[0]):
            names.append(f"z{j + 1}")
            lo.append(-c_max)
            hi.append(c_max)
    for nm, a, b in opts.free:
        names.append(nm)
        lo.append(a)
        hi.append(b)
    # -- objective floor ----------------------------------------------------------------------
    pb = _Problem(
        model=model, gains=gains, n=n, m=m, blocks=blocks, kv_form=opts.kv_form, free=opts.free, C0=C0,
        basis=basis, lo=np.array(lo), hi=np.array(hi), names=tuple(names), margin=opts.margin,
        kv_min=opts.kv_min, kv_max=opts.kv_max, objective=opts.objective, sigma_floor=1.0,
        effort_max=opts.effort_max,
    )
    box = opts.box if opts.box is not None and not opts.box.empty else None
    n_vertices = 0
    if box is not None:
        step("tune: box")
        loop = compile_loop(system, perturb=[r.name for r in box.params], option=box_option(box))
        for act in box.actuator:
            if act.index is not None and act.index >= loop.m:
                raise UsageError(f"{act.option}: input {act.index + 1} does not exist (the system has {loop.m})")
        theta, lam, n_vertices = box_points(loop, box)
        pb.robust = (loop, theta, lam, tuple(gains.index(g) for g in loop.gains))
    Kv_start = blocks["Kv"][0]
    x_start = _start_vector(pb, start_gain, Kv_start, start_params)
    start: TuneDesign | None = None
    if x_start is not None:
        _, fig0, _, effort0 = _eval_figs(pb, x_start)
        k0 = float(cols["K_norm"].values[0]) if "K_norm" in cols else math.nan
        start = replace(_design(pb, x_start, fig0), K_norm=k0 if math.isfinite(k0) else None, effort=effort0)
    if opts.objective is TuneObjective.DAMPING:
        floor = opts.sigma_min if opts.sigma_min is not None else (start.sigma if start is not None else math.nan)
        if not (math.isfinite(floor) and floor > 0):
            raise UsageError(
                f"{opts.naming.value('objective', 'damping')} needs {opts.naming('sigma_min')} (the starting design does not decay)"
            )
        pb.sigma_floor = floor
    pb.count = 0
    step("tune: global search")
    x_in = None if x_start is None else np.clip(x_start, pb.lo, pb.hi)
    best, best_fixed, n_global, n_local = _staged_search(pb, x_in, opts)
    evaluations = n_global + n_local
    # -- snap, write, verify -------------------------------------------------------------------
    step("tune: verification")
    bounds = {g: (lo_k[g], k_max) for g in gains}
    bounds["Kv"] = (opts.kv_min, opts.kv_max)
    base: dict[str, Any] = dict(path=spec.path, system=system.name, objective=opts.objective, variables=tuple(names),
                bounds=bounds, start=start, evaluations=evaluations, global_evaluations=n_global,
                local_evaluations=n_local, corrected=model.corrected, kv_form=opts.kv_form,
                free_correction=opts.free_correction, effort_max=opts.effort_max)
    score_best, fig_best, ok_best, effort_best = _eval_figs(pb, best)
    if not ok_best:
        return TuneResult(status=TuneStatus.NOT_FOUND, tuned=None, verdict=None, reason=None, max_re=None,
                          seconds=time.perf_counter() - t0, yaml=None,
                          message="no candidate within the bounds satisfies (8) with the margin", **base)
    e_max = opts.effort_max
    if e_max is not None and (effort_best is None or effort_best > e_max * (1 - EFFORT_MARGIN)):
        return TuneResult(status=TuneStatus.NOT_FOUND, tuned=None, verdict=None, reason=None, max_re=None,
                          seconds=time.perf_counter() - t0, yaml=None,
                          message=_effort_not_met(opts, effort_best, fig_best[0]), **base)
    last_fail: tuple[str | None, str | None, float | None] | None = None
    effort_fail: float | None = None
    for digits in range(opts.digits, 13):
        snapped = _snap(pb, best, digits, basis_exact, corr_exact)
        if best_fixed is not None:
            other = _snap(pb, best_fixed, digits, basis_exact, corr_exact)
            if other is not None and (snapped is None or pb.evaluate(other[0][None])[0][0]
                                      < pb.evaluate(snapped[0][None])[0][0]):
                snapped = other
        if snapped is None:
            continue
        x_s, texts = snapped
        sc, fig_s, ok_s, _ = _eval_figs(pb, x_s)
        if not ok_s or (sc > score_best + 1e-3 * abs(score_best) + 1e-12 and digits < 12):
            continue
        new_text = tuned_text(
            file_text, spec.path, gains=texts["gains"], Kv=texts["Kv"], correction=texts["correction"],
            params=texts["params"],
        )
        verdict, reason, max_re, eig, rob_check, k_norm, effort_v = _verify(new_text, spec.path, opts)
        if verdict == "pass" and eig is not None and e_max is not None and not (
            effort_v is not None and effort_v <= e_max
        ):
            # check's own figure on the written (rounded) design breaks the bound: not a pass
            last_fail, effort_fail = (verdict, reason, max_re), (math.inf if effort_v is None else effort_v)
            continue
        if verdict == "pass" and eig is not None:
            fig_v = _figs_of(eig)
            design = replace(_design(pb, x_s, fig_v, texts), K_norm=k_norm, effort=effort_v)
            base["check_effort"] = effort_v
            if box is not None:
                rob = replace(_robust_figures(pb, box, x_s, fig_v[0], x_start, n_vertices, rob_check), design=design)
                if not (rob.hurwitz and rob.check_verdict == "pass"):
                    return TuneResult(
                        status=TuneStatus.NOT_FOUND, tuned=None, verdict=verdict, reason=reason, max_re=max_re,
                        seconds=time.perf_counter() - t0, yaml=None, robust=rob,
                        message=_not_robust(rob), **base,
                    )
                return TuneResult(
                    status=TuneStatus.TUNED, tuned=design, verdict=verdict, reason=reason, max_re=max_re,
                    seconds=time.perf_counter() - t0, yaml=new_text, robust=rob,
                    message=_message(opts.objective, start, design) + _robust_message(rob), **base,
                )
            return TuneResult(
                status=TuneStatus.TUNED, tuned=design, verdict=verdict, reason=reason, max_re=max_re,
                seconds=time.perf_counter() - t0, yaml=new_text,
                message=_message(opts.objective, start, design), **base,
            )
        last_fail, effort_fail = (verdict, reason, max_re), None
    fv, fr, fmr = last_fail if last_fail is not None else (None, None, None)
    if effort_fail is not None:
        assert e_max is not None
        bound_text = opts.naming.value("effort_max", f"{e_max:g}")
        message = (
            f"check passes the rounded design, but its linearization does not decay, so it has no effort"
            f" figure and {bound_text} is not confirmed: no design is reported" if math.isinf(effort_fail)
            else f"check passes the rounded design, but its effort on the written file, {effort_fail:.6g},"
            f" breaks {bound_text}: no design is reported"
        )
        return TuneResult(
            status=TuneStatus.NOT_FOUND, tuned=None, verdict=fv, reason=fr, max_re=fmr,
            seconds=time.perf_counter() - t0, yaml=None,
            check_effort=None if math.isinf(effort_fail) else effort_fail, message=message, **base,
        )
    return TuneResult(
        status=TuneStatus.NOT_FOUND, tuned=None, verdict=fv, reason=fr, max_re=fmr,
        seconds=time.perf_counter() - t0, yaml=None,
        message=_not_found(fv, fr, fmr, model.corrected), **base,
    )


def _effort_not_met(opts: TuneOptions, effort: float | None, sigma: float) -> str:
    """The outcome when no candidate found holds the effort bound."""
    bound = opts.naming.value("effort_max", f"{opts.effort_max:g}")
    if effort is None:
        return (f"no candidate within the bounds meets {bound}: none found has a decaying linearization,"
                " so none has an effort figure")
    return (f"no candidate within the bounds meets {bound}: the best found needs a peak |u - u*| of"
            f" {effort:.6g} per unit offset (decay rate {sigma:.4g})")


def _robust_figures(
    pb: _Problem, box: Box, x: FloatArray, nominal_sigma: float, x_start: FloatArray | None, n_vertices: int,
    check: tuple[str, float] | None,
) -> TuneRobust:
    """The worst case over the box of the design ``x`` (and of the start), and check's robust figures."""
    assert pb.robust is not None
    loop, theta, lam, order = pb.robust
    X = np.atleast_2d(x) if x_start is None else np.vstack([x, x_start])
    xg, xkv, xc, xp = pb.split(X)
    blk = pb.design_blocks(xp)
    C, _, _ = pb.correction(blk, xc, X.shape[0])
    N = X.shape[0]
    Cd = np.zeros((N, pb.m, pb.n)) if C is None else np.array(C, dtype=float)
    design = Design(np.exp(xg)[:, list(order)], np.array(pb.kv_matrix(xkv), dtype=float), Cd)
    wsig, at, _ = worst_decay_rate(loop, design, theta, lam)
    j = int(at[0])
    where: dict[str, float] = {}
    for r in box.params:
        where[r.name] = float(theta[j, loop.params.index(r.name)])
    for a in box.actuator:
        where["actuator" if a.index is None else f"actuator[{a.index + 1}]"] = float(lam[j, 0 if a.index is None else a.index])
    hur = bool(closed_loops(loop, Design(design.gains[:1], design.Kv[:1], design.C[:1]), theta, lam).hurwitz.all())
    return TuneRobust(
        box=box_texts(box), points=int(theta.shape[0]), vertices=n_vertices, worst_sigma=float(wsig[0]),
        worst_max_re=float(-wsig[0]), worst_at=where, nominal_sigma=float(nominal_sigma),
        start_worst_sigma=None if x_start is None else float(wsig[1]), hurwitz=hur,
        check_verdict=None if check is None else check[0], check_worst_max_re=None if check is None else check[1],
    )


def _robust_message(r: TuneRobust) -> str:
    return (f"; worst-case decay rate {r.worst_sigma:.4g} over the box ({r.points} points: {r.vertices} vertices"
            f" and a Sobol sample, not a proof), check --perturb: robust {r.check_verdict}")


def _not_robust(r: TuneRobust) -> str:
    at = ", ".join(f"{k} = {v:.6g}" for k, v in r.worst_at.items())
    return (f"no design within the bounds has a hurwitz worst case over the box: the best worst case is"
            f" max Re = {r.worst_max_re:.4g} (at {at}; nominal decay rate {r.nominal_sigma:.4g}),"
            f" check --perturb: robust {r.check_verdict}")


def _not_found(verdict: str | None, reason: str | None, max_re: float | None, corrected: bool) -> str:
    text = "the best candidate does not pass check" + (f" ({verdict}: {reason})" if verdict else "")
    if max_re is not None and max_re >= 0:
        text += f": no candidate within the bounds has a hurwitz linearization (best max Re = {max_re:.4g})"
        if not corrected:
            text += "; the corrected law may have one (--correct)"
    return text


def _message(objective: TuneObjective, start: TuneDesign | None, d: TuneDesign) -> str:
    if not d.sigma > 0:
        return ("check passes the tuned design, but its linearization is marginal (sigma = 0):"
                " no candidate within the bounds moves the slowest mode off the imaginary axis")
    what = (f"decay rate {d.sigma:.4g} (time constant {d.time_constant:.4g} s)"
            if objective is TuneObjective.DECAY else f"zeta_min {d.zeta_min:.4g} at decay rate {d.sigma:.4g}")
    if start is not None and start.sigma > 0 and objective is TuneObjective.DECAY:
        what += f", {d.sigma / start.sigma:.3g} times the starting design's"
    return f"check passes the tuned design: {what}"


def _start_vector(
    pb: _Problem, gains: Mapping[str, float], Kv: FloatArray, params: Mapping[str, float]
) -> FloatArray | None:
    """The starting design in search coordinates (None when Kv has no such form)."""
    x: list[float] = [math.log(gains[g]) if gains[g] > 0 else math.nan for g in pb.gains]
    Kv = np.asarray(Kv, dtype=float)
    m = pb.m
    if not np.isfinite(Kv).all():
        return None
    if pb.kv_form is KvForm.SCALAR:
        c = float(np.mean(np.diag(Kv)))
        if not np.allclose(Kv, c * np.eye(m), rtol=1e-12, atol=0) or c <= 0:
            return None
        x.append(math.log(c))
    elif pb.kv_form is KvForm.DIAGONAL:
        d = np.diag(Kv)
        if not np.allclose(Kv, np.diag(d), rtol=1e-12, atol=0) or (d <= 0).any():
            return None
        x += [math.log(float(v)) for v in d]
    else:
        try:
            L = np.linalg.cholesky((Kv + Kv.T) / 2)
        except np.linalg.LinAlgError:
            return None
        for r in range(m):
            for c in range(r + 1):
                x.append(math.log(L[r, c]) if r == c else float(L[r, c]))
    x += [0.0] * pb.n_c
    x += [float(params[nm]) for nm, _, _ in pb.free]
    out = np.array(x)
    return out if np.isfinite(out).all() else None


def _values(pb: _Problem, x: FloatArray, norms: Sequence[float]) -> list[float]:
    """The design's values at ``x``: gains, Kv entries, correction coefficients, parameters."""
    xg, xkv, xc, xp = pb.split(x[None])
    vals = [float(np.exp(v)) for v in xg[0]]
    Kv = pb.kv_matrix(xkv)[0]
    m = pb.m
    if pb.kv_form is KvForm.FULL:
        vals += [float(Kv[r, c]) for r in range(m) for c in range(r, m)]
    elif pb.kv_form is KvForm.DIAGONAL:
        vals += [float(Kv[i, i]) for i in range(m)]
    else:
        vals.append(float(Kv[0, 0]))
    vals += [float(z) / nb for z, nb in zip(xc[0], norms, strict=True)]
    vals += [float(v) for v in xp[0]]
    return vals


def _rounded(x: float, digits: int) -> tuple[str, ...]:
    """``x`` rounded down and up to ``digits`` significant digits (one text when exact)."""
    from decimal import ROUND_CEILING, ROUND_FLOOR

    if x == 0 or not math.isfinite(x):
        return ("0",)
    d = Decimal(repr(float(x)))
    exp = d.adjusted() - digits + 1
    q = Decimal(1).scaleb(exp)
    out = []
    for mode in (ROUND_FLOOR, ROUND_CEILING):
        t = format(d.quantize(q, rounding=mode).normalize(), "f")
        out.append(t[:-2] if t.endswith(".0") else t)
    return tuple(dict.fromkeys(out))


def _assemble(
    pb: _Problem, texts: Sequence[str], norms: Sequence[float], basis_exact: Sequence[sp.Matrix], corr_exact: Any
) -> tuple[FloatArray, dict[str, Any]] | None:
    """Search vector and file texts of a design given as value texts (order of :func:`_values`)."""
    it = iter(texts)
    m = pb.m
    gains = {g: next(it) for g in pb.gains}
    if pb.kv_form is KvForm.FULL:
        up = {(r, c): next(it) for r in range(m) for c in range(r, m)}
        kv_t = [[up[(min(r, c), max(r, c))] for c in range(m)] for r in range(m)]
    elif pb.kv_form is KvForm.DIAGONAL:
        diag = [next(it) for _ in range(m)]
        kv_t = [[diag[r] if r == c else "0" for c in range(m)] for r in range(m)]
    else:
        c0 = next(it)
        kv_t = [[c0 if r == c else "0" for c in range(m)] for r in range(m)]
    coef = [next(it) for _ in range(pb.n_c)]
    params = {nm: next(it) for nm, _, _ in pb.free}
    Kv_s = np.array([[float(_rat(t)) for t in row] for row in kv_t])
    try:
        L = np.linalg.cholesky(Kv_s)
    except np.linalg.LinAlgError:
        return None
    if any(float(_rat(v)) <= 0 for v in gains.values()):
        return None
    xs: list[float] = [math.log(float(_rat(gains[g]))) for g in pb.gains]
    if pb.kv_form is KvForm.SCALAR:
        xs.append(math.log(Kv_s[0, 0]))
    elif pb.kv_form is KvForm.DIAGONAL:
        xs += [math.log(Kv_s[i, i]) for i in range(m)]
    else:
        for r in range(m):
            for c in range(r + 1):
                xs.append(math.log(L[r, c]) if r == c else float(L[r, c]))
    # The file's own correction: key stays; --correct without one writes min-norm.
    correction: Any = (
        "min-norm" if (pb.C0 is not None or (pb.free and pb.model.corrected))
        and pb.model.system.correction_spec is None else None
    )
    if pb.basis is not None and basis_exact:
        assert corr_exact is not None
        C = sp.Matrix(corr_exact.C)
        for t, b in zip(coef, basis_exact, strict=True):
            C = C + _rat(t) * b
        correction = [[_exact_entry(e) for e in C.row(i)] for i in range(C.shape[0])]
        xs += [float(_rat(t)) * nb for t, nb in zip(coef, norms, strict=True)]
    xs += [float(_rat(params[nm])) for nm, _, _ in pb.free]
    return np.array(xs), {"gains": gains, "Kv": kv_t, "correction": correction, "params": params}


def _snap(
    pb: _Problem, x: FloatArray, digits: int, basis_exact: Sequence[sp.Matrix], corr_exact: Any
) -> tuple[FloatArray, dict[str, Any]] | None:
    """The best design whose values are ``x``'s rounded down or up to ``digits`` significant digits.

    Every combination of the two roundings is evaluated in one stack (the nearest
    rounding only when there are more than 4096); the spectral abscissa is not
    Lipschitz where eigenvalues coalesce, so the nearest rounding can lose more
    than the best neighbour.  None when no rounded design is admissible.
    """
    import itertools

    norms = [float(np.linalg.norm(np.array(b.evalf(30).tolist(), dtype=float))) for b in basis_exact]
    if pb.basis is None:
        norms = []
    vals = _values(pb, x, norms)
    options = [_rounded(v, digits) for v in vals]
    if math.prod(len(o) for o in options) > 4096:
        options = [(short_decimal(v, digits),) for v in vals]
    cands = [c for texts in itertools.product(*options)
             if (c := _assemble(pb, texts, norms, basis_exact, corr_exact)) is not None]
    if not cands:
        return None
    X = np.array([c[0] for c in cands])
    score, _, _, ok = pb.evaluate(X)
    score = np.where(ok, score, np.inf)
    j = int(np.argmin(score))
    return cands[j] if np.isfinite(score[j]) else None


def _exact_entry(e: sp.Expr) -> str:
    if isinstance(e, sp.Rational):
        return str(e)
    return repr(float(e))


def _verify(
    text: str, path: str, opts: TuneOptions
) -> tuple[str, str, float | None, list[complex] | None, tuple[str, float] | None, float | None, float | None]:
    """check on the tuned file's text: verdict, reason code, max Re and eigenvalues of its linearization,
    with a box check's robust verdict and worst max Re over it (check's own route), |K| of the
    linearization and its effort (largest over inputs and coordinates; None where check has no figure)."""
    from ..analysis.check import CheckOptions, check_system
    from ..model.spec import parse_spec
    from ..model.system import build_system

    spec = parse_spec(text, path, partial=True)
    system = build_system(spec, dict(opts.set))
    box = opts.box if opts.box is not None and not opts.box.empty else None
    res = check_system(system, CheckOptions(set=dict(opts.set), correct=opts.correct, box=box, margins=box is None, naming=opts.naming))
    lin = res.correction.linearization if res.correction is not None else res.linearization
    rob = None
    if box is not None and res.robustness is not None and res.robustness.box is not None:
        bx = res.robustness.box
        rob = ("pass" if bx.passed else "fail", float(bx.worst_max_re))
    if lin is None:
        return res.verdict.value, res.reason_code, None, None, rob, None, None
    perf = lin.performance
    k_norm = None if perf is None else float(perf.feedback.norm)
    effort = None if perf is None or perf.effort is None else float(perf.effort.largest)
    return res.verdict.value, res.reason_code, float(lin.max_real_part), list(lin.eigenvalues), rob, k_norm, effort
