"""The Python API: ``import idapbc_cli as ip``.

This module owns the functions a notebook or script calls instead of the command
line: :func:`load` (a system file), :func:`check` (the full analysis of one
system, the same result ``idapbc check`` renders), :func:`sweep` (the columns
of ``idapbc sweep`` as numpy arrays), :func:`linearize` (the linear model at q_d
for python-control), :func:`simulate` and :func:`region` (``idapbc simulate`` and
``idapbc region``).  ``System.from_sympy`` builds a system
without a file (:mod:`idapbc_cli.model.fromsympy`).  Results render themselves:
``str(result)`` is the text report and ``result._repr_markdown_()`` the markdown
Jupyter shows.  Messages name keywords of these functions, not command-line options.

Every call runs under one hard ``deadline`` (seconds, default
:data:`idapbc_cli.base.deadline.DEFAULT_DEADLINE` = 60, ``None`` or 0 for none), in a
worker process as the command line does (:mod:`idapbc_cli.base.deadline`), so that the
answer is the same from the command line, from a script and from a worker thread.
When it runs out, :func:`check` returns an inconclusive result (reason
``out-of-time``, its check ``deadline`` naming the step), and :func:`load`,
:func:`sweep` and ``ip.controller`` raise :class:`~idapbc_cli.base.deadline.DeadlineExpired`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .analysis.check import (
    CheckOptions,
    CheckResult,
    check_system,
    identity_of,
    load_system,
    out_of_time,
)
from .analysis.performance import Thresholds
from .base.deadline import DEFAULT_DEADLINE, DeadlineExpired, check_deadline, run
from .base.errors import UsageError
from .base.naming import API
from .model.system import System
from .output import render as _render  # noqa: F401 - str() of results (base.present)
from .output import render_interop as _render_interop  # noqa: F401 - str() and markdown of linearize, simulate, region
from .output import render_tune as _render_tune  # noqa: F401 - str() and markdown of ip.tune's result
from .output import report as _report  # noqa: F401 - Jupyter markdown of results (base.present)
from .sweeps.result import SweepResult

__all__ = ["SweepResult", "check", "linearize", "load", "region", "simulate", "sweep", "tune"]


def _text(value: Any) -> str:
    """Expression text for a value given to the API (parsed safely, exact decimals)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        raise UsageError(f"expected a number or expression text, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise UsageError(f"expected a finite number, got {value!r}")
    if isinstance(value, int | float | str):
        return str(value)
    import sympy as sp

    if isinstance(value, sp.Expr) and not value.free_symbols:
        from .model.fromsympy import admissible

        admissible(value, "value")  # before str(): 10**5000 has no decimal text
        return str(value)
    raise UsageError(f"expected a number, a sympy number or expression text, got {type(value).__name__}")


def _found(value: Any) -> str:
    """The value a caller gave, for a message: its repr, shortened, with its type when that helps."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return text if isinstance(value, int | float | str | bool | None) else f"{text} ({type(value).__name__})"


def _path_or_system(value: Any, what: str = "system") -> System | str | Path:
    """``value`` when it is a System, a file name or a path."""
    if isinstance(value, System | Path) or (isinstance(value, str) and value):
        return value
    raise UsageError(f"{what}: expected a System (ip.load, System.from_sympy) or a file name, got {_found(value)}")


def _mapping(value: Any, what: str) -> Mapping[str, Any]:
    """``value`` when it is None (an empty mapping) or a mapping with text keys."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise UsageError(f"{what}: expected a mapping of name to value (a dict), got {_found(value)}")
    for key in value:
        if not isinstance(key, str):
            raise UsageError(f"{what}: expected names (text) as keys, got {_found(key)}")
    return value


def _flag(value: Any, what: str) -> bool:
    """``value`` when it is True or False (numpy's bools too)."""
    if not isinstance(value, bool | np.bool_):
        raise UsageError(f"{what}: expected True or False, got {_found(value)}")
    return bool(value)


def _positive(value: Any, what: str) -> float:
    """``value`` when it is a finite real number > 0."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise UsageError(f"{what}: expected a finite number > 0, got {_found(value)}")
    if not (math.isfinite(float(value)) and value > 0):
        raise UsageError(f"{what}: expected a finite number > 0, got {_found(value)}")
    return float(value)


def load(
    path: str | Path,
    set: Mapping[str, Any] | None = None,  # noqa: A002 - the CLI's --set
    *,
    deadline: float | None = DEFAULT_DEADLINE,
) -> System:
    """Read and build a system file.

    Parameters
    ----------
    path
        The YAML system file.
    set
        Parameter overrides: name -> number, expression text or None (a free symbol).
    deadline
        Seconds the loading may take (the values of parameters and expressions are
        resolved exactly); None or 0: no deadline.

    Returns
    -------
    System

    Raises
    ------
    IdapbcError
        When the file or an override is invalid (``FILE:LINE:COL: message``).
    DeadlineExpired
        When the deadline ran out (naming the step).
    """
    seconds = check_deadline(deadline, "deadline=")
    if not isinstance(path, str | Path) or isinstance(path, str) and not path:
        raise UsageError(f"path: expected a file name or a path, got {_found(path)}")
    overrides = {k: _text(v) for k, v in _mapping(set, "set").items()}
    return run(lambda: load_system(path, overrides, label="set"), seconds)


def check(
    system: System | str | Path,
    gains: Mapping[str, Any] | None = None,
    *,
    set: Mapping[str, Any] | None = None,  # noqa: A002 - the CLI's --set
    lmi: bool = False,
    objective: str = "min-gain",
    k_max: float | None = None,
    theorem_only: bool = False,
    scan: bool = False,
    scan_range: tuple[float, float] | None = None,
    linearize: bool = True,
    correct: bool = False,
    perturb: Mapping[str, Any] | Sequence[str] | None = None,
    actuator_gain: Any = None,
    samples: int = 1024,
    fragile_threshold: float | str = 0.1,
    margins: bool = True,
    kv: Any = None,
    slow_decay_factor: float = 100.0,
    min_damping: float = 0.05,
    deadline: float | None = DEFAULT_DEADLINE,
) -> CheckResult:
    """Check a system: model checks, condition (8), bounds, linearization and verdict.

    Parameters
    ----------
    system
        From :func:`load` or ``System.from_sympy`` (a path is loaded first).
    gains
        Gain values to check (numbers, sympy numbers or expression text); every
        gain or none.  Default: the file's ``gains:``, else the probe.
    set
        Parameter overrides as for :func:`load` (name -> number, expression text or
        None), applied on top of the system's own (a System read from a file is
        rebuilt from it; one from ``System.from_sympy`` has no file and refuses them).
    lmi, objective, k_max, theorem_only, scan, scan_range, linearize
        As the options of ``idapbc check`` (``objective``: min-gain, max-margin
        with ``k_max``, or feasible).  ``lmi``, ``objective`` and ``k_max`` choose
        the probe's gains when none are given.
    correct
        Judge the corrected law u - C (q - q_d) (docs/method.md, "The exactness
        correction"); its verdict becomes the result's, and ``result.correction``
        holds C, beta_C, the bounds and the corrected linearization.
    perturb
        The plant's parameter errors (docs/method.md, "Robustness"): texts as
        ``--perturb`` (``["M_c=-10%:+10%"]``) or a mapping name -> ``"-10%:+10%"``
        or ``(lo, hi)`` (absolute values).  The law stays nominal.
    actuator_gain
        ``"0.8:1.2"`` or ``(0.8, 1.2)`` for every input, or a mapping input
        number (from 1) -> range.
    samples
        Interior points of the box (scrambled Sobol, fixed seed) besides its vertices.
    fragile_threshold
        The ``fragile`` warning below this relative margin (0.1 or ``"10%"``).
    margins
        Measure the margins of a hurwitz linearization (actuator gain, each
        physical parameter); ``result.robustness`` holds them and the box verdict
        (``result.robust_passed``).
    kv
        The damping gain Kv instead of the system's: a number (Kv = kv * I), a
        nested list, a numpy array, a sympy matrix or text ``"2,0;0,3"``;
        symmetric positive definite (:func:`idapbc_cli.gains.damping_matrix`).
    slow_decay_factor, min_damping
        Thresholds of the ``slow-decay`` and ``low-damping`` warnings
        (docs/method.md, "Closed-loop figures"); they never change the verdict.
        ``result.linearization.performance`` holds the figures and K.
    deadline
        Seconds the whole call may take (loading a path included); None or 0:
        no deadline.  When it runs out the result is inconclusive (reason
        ``out-of-time``), never a different pass or fail.

    Returns
    -------
    CheckResult
        ``str()`` is the text report; ``verdict``, ``reason_code``, ``case``,
        ``rho``, ``bounds`` and ``linearization`` hold the figures.
    """
    seconds = check_deadline(deadline, "deadline=")
    design = _design(system, set, gains, lmi=lmi, objective=objective, k_max=k_max, correct=correct, kv=kv)
    flags = {
        what: _flag(value, what)
        for what, value in (("theorem_only", theorem_only), ("scan", scan), ("linearize", linearize))
    }
    rng = _scan_range(scan_range)
    box, threshold = _box(perturb, actuator_gain, samples), _threshold(fragile_threshold)
    with_margins = _flag(margins, "margins")
    try:
        built = design.built(seconds)
    except DeadlineExpired as exc:
        return out_of_time(*design.identity(), exc.message)
    opts = design.options(
        built, theorem_only=flags["theorem_only"], scan=flags["scan"], scan_range=rng, linearize=flags["linearize"],
        box=box, fragile_threshold=threshold, margins=with_margins,
        thresholds=Thresholds(slow_decay_factor, min_damping).validated("slow_decay_factor=", "min_damping="),
    )
    try:
        return run(lambda: check_system(built, opts), seconds)
    except DeadlineExpired as exc:
        return out_of_time(built.spec.path, built.name, built.n, built.m, built.gain_names, exc.message)


@dataclass(frozen=True)
class _Design:
    """The design :func:`check` and :func:`linearize` judge: the system, ``set``, and the options that pick the gains.

    Made by :func:`_design` (every argument checked before anything is loaded);
    :meth:`build` loads or rebuilds the system (:meth:`built`: under a deadline of its
    own, for check's out-of-time result), :meth:`options` are check's options.
    """

    system: System | str | Path
    overrides: dict[str, str]
    gains: dict[str, Any]
    lmi: bool
    objective: str
    k_max: float | None
    correct: bool
    kv: Any

    def build(self) -> System:
        """The system with ``set`` applied (no deadline of its own): a path loaded, a System from a file
        rebuilt from its spec, on top of its own overrides.

        Raises
        ------
        UsageError
            When ``set`` is given for a system built by ``System.from_sympy`` (no file to rebuild).
        IdapbcError
            When the file or an override is invalid.
        """
        system = self.system
        if not isinstance(system, System):
            return load_system(system, self.overrides, label="set")
        if not self.overrides:
            return system
        if not system.spec.M:  # System.from_sympy keeps no file's entries (tests/test_interop.py)
            raise UsageError(
                f"set: {system.name} was built by System.from_sympy, which has no file to apply overrides to;"
                " give the values in its params="
            )
        from .model.system import build_system

        return build_system(system.spec, {**system.overrides, **self.overrides}, label="set")

    def built(self, seconds: float | None) -> System:
        """:meth:`build` under its own deadline (in a worker; a System without ``set`` as it is).

        Raises
        ------
        DeadlineExpired
            When loading ran out of time.
        """
        if isinstance(self.system, System) and not self.overrides:
            return self.system
        return run(self.build, seconds)

    def identity(self) -> tuple[str, str, int, int, tuple[str, ...]]:
        """Path, name, n, m and gains for :func:`~idapbc_cli.analysis.check.out_of_time` when loading ran out."""
        s = self.system
        if isinstance(s, System):
            return s.spec.path, s.name, s.n, s.m, s.gain_names
        return identity_of(s)

    def options(self, built: System, **more: Any) -> CheckOptions:
        """check's options for ``built``: the design's, and ``more`` (the rest of :class:`CheckOptions`)."""
        return CheckOptions(
            set=dict(built.overrides), gains=self.gains, force_lmi=self.lmi, objective=self.objective,
            k_max=self.k_max, correct=self.correct, gain_label="gains=", kv=self.kv, kv_label="kv=", naming=API,
            **more,
        )


def _design(
    system: Any, set: Any, gains: Any, *, lmi: Any, objective: Any, k_max: Any, correct: Any, kv: Any  # noqa: A002
) -> _Design:
    """The design-selecting arguments of :func:`check` and :func:`linearize`, checked (one place for both)."""
    target = _path_or_system(system)
    overrides = {k: _text(v) for k, v in _mapping(set, "set").items()}
    with_lmi = _flag(lmi, "lmi")
    if objective not in ("min-gain", "max-margin", "feasible"):
        raise UsageError(f"objective: expected 'min-gain', 'max-margin' or 'feasible', got {_found(objective)}")
    if objective == "max-margin" and k_max is None:
        raise UsageError("objective='max-margin' needs k_max (the bound on every gain), got k_max=None")
    bound = None if k_max is None else _positive(k_max, "k_max")
    given = _given_gains(gains)
    return _Design(target, overrides, given, with_lmi, objective, bound, _flag(correct, "correct"), kv)


def _range_text(v: Any, what: str) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, Sequence) and len(v) == 2:
        return f"{_text(v[0])}:{_text(v[1])}"
    raise UsageError(f"{what}: expected 'LO:HI' or (lo, hi), got {v!r}")


def _box(perturb: Any, actuator: Any, samples: int) -> Any:
    """The uncertainty box of ``perturb=`` and ``actuator_gain=`` (None when empty)."""
    from .analysis.robust import uncertainty_box

    items: list[str] = []
    if isinstance(perturb, Mapping):
        items = [f"{k}={_range_text(v, f'perturb[{k}]')}" for k, v in perturb.items()]
    elif perturb is not None:
        if isinstance(perturb, str):
            raise UsageError("perturb=: expected a list of 'NAME=LO:HI' texts or a mapping, not one string")
        items = [str(t) for t in perturb]
    acts: list[str] = []
    if isinstance(actuator, Mapping):
        acts = [f"{k}={_range_text(v, f'actuator_gain[{k}]')}" for k, v in actuator.items()]
    elif actuator is not None:
        acts = [_range_text(actuator, "actuator_gain=")]
    return uncertainty_box(items, acts, samples)


def _threshold(value: float | str) -> float:
    from .analysis.robust import parse_threshold

    return parse_threshold(value, "fragile_threshold=")


def _scan_range(value: Any) -> tuple[float, float] | None:
    """``scan_range`` as (lo, hi) with 0 < lo < hi, or None."""
    if value is None:
        return None
    if isinstance(value, str) or not isinstance(value, Sequence) or len(value) != 2:
        raise UsageError(f"scan_range: expected a pair (lo, hi) of numbers with 0 < lo < hi, got {_found(value)}")
    lo, hi = (_positive(v, "scan_range") for v in value)
    if not lo < hi:
        raise UsageError(f"scan_range: expected a pair (lo, hi) of numbers with 0 < lo < hi, got {_found(value)}")
    return lo, hi


def _axes(grid: Any) -> list[tuple[str, np.ndarray]]:
    """The swept names and their values: a mapping name -> values, or grid texts."""
    import sympy as sp

    from .sweeps.points import parse_grid

    expected = "a mapping of name to values (a dict) or grid texts 'NAME=START:STOP:NUM[:log]'"
    if isinstance(grid, Mapping):
        axes = []
        for key, v in grid.items():
            k = key.name if isinstance(key, sp.Symbol) else key  # a gain or parameter symbol names itself
            if not isinstance(k, str):
                raise UsageError(f"grid: expected names (text or sympy Symbols) as keys, got {_found(key)}")
            try:
                values = np.atleast_1d(np.asarray(v, dtype=float))
            except (TypeError, ValueError):
                raise UsageError(f"grid[{k!r}]: expected a list of numbers, got {_found(v)}") from None
            if values.ndim != 1 or values.size == 0:
                raise UsageError(f"grid[{k!r}]: expected a non-empty list of numbers, got {_found(v)}")
            if not np.isfinite(values).all():
                raise UsageError(f"grid[{k!r}]: expected finite numbers, got {float(values[~np.isfinite(values)][0])}")
            axes.append((k, values))
        return axes
    if isinstance(grid, str) or not isinstance(grid, Sequence):
        raise UsageError(f"grid: expected {expected}, got {_found(grid)}")
    for text in grid:
        if not isinstance(text, str):
            raise UsageError(f"grid: expected {expected}, got the item {_found(text)}")
    return [(g.name, g.values()) for g in (parse_grid(text, "grid") for text in grid)]


def _chunk(value: Any) -> int:
    """``chunk`` when it is a whole number >= 1."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise UsageError(f"chunk: expected a whole number of points >= 1, got {_found(value)}")
    return int(value)


def sweep(
    system: System | str | Path,
    grid: Mapping[str, Any] | Sequence[str],
    *,
    gains: Mapping[str, Any] | None = None,
    linearize: bool = False,
    chunk: int = 65536,
    correct: bool = False,
    perturb: Mapping[str, Any] | Sequence[str] | None = None,
    actuator_gain: Any = None,
    samples: int = 1024,
    kv: Any = None,
    deadline: float | None = DEFAULT_DEADLINE,
) -> SweepResult:
    """Evaluate a design space, as ``idapbc sweep`` does; the columns as numpy arrays.

    Parameters
    ----------
    system
        From :func:`load` (parameters and gains can be swept) or
        ``System.from_sympy`` (gains only).
    grid
        Name -> values (a Cartesian product, the last name varying fastest), or
        grid texts ``"NAME=START:STOP:NUM[:log]"``.
    gains
        Fixed values of the gains that are not swept.
    linearize
        Also decide the linearized closed loop at each point.
    chunk
        Points evaluated together.
    correct
        Judge the corrected law u - C (q - q_d) at every point (minimum-norm C,
        or the file's ``correction:`` C); the columns ``corrected``,
        ``skew_residual`` and ``C_i_j`` are added.
    perturb, actuator_gain, samples
        As for :func:`check`: each point's design (at its probe or given gains)
        on the sampled box, the columns ``robust_worst_max_re`` and ``robust``
        (True: every sampled point hurwitz; sampling is not a proof).  Only
        gains may be swept then; ``linearize`` is implied.
    kv
        A fixed damping gain instead of the system's, as :func:`check` takes it.
        To sweep Kv, put ``"Kv"`` (Kv = x I) or ``"Kv[i,j]"`` in ``grid`` (with
        ``linearize=True``).
    deadline
        Seconds the whole sweep may take; None or 0: no deadline.

    Returns
    -------
    SweepResult
        One read-only array per column of ``idapbc sweep`` (``result["k"]``;
        ``result.columns``: ``index``, the swept names, ``verdict``, ``reason``,
        ``feasible``, ...): floats (NaN where missing), integers, or objects (text,
        and True/False/None for yes/no columns).  ``len(result)`` points; iterating
        yields each row as a dict; ``to_pandas()`` / ``to_polars()`` give a data frame.

    Raises
    ------
    UsageError
        When an argument is not what is expected (naming it, the expected and the
        found value), or a swept gain is not positive.
    DeadlineExpired
        When the deadline ran out (naming the step).
    """
    seconds = check_deadline(deadline, "deadline=")
    system = _path_or_system(system)
    axes = _axes(grid)
    if not axes:
        raise UsageError(f"grid: expected at least one name, got {_found(grid)}")
    from .sweeps.points import grid_size

    grid_size([(nm, len(v)) for nm, v in axes], API)  # before the mesh is made (it was a MemoryError)
    fixed = {k: _text(v) for k, v in _mapping(gains, "gains").items()}
    box = _box(perturb, actuator_gain, samples)
    options = (_flag(linearize, "linearize") or box is not None, _chunk(chunk), _flag(correct, "correct"))
    return run(lambda: _sweep(system, axes, fixed, *options, box=box, kv=kv), seconds)


def _sweep(
    system: System | str | Path,
    axes: list[tuple[str, np.ndarray]],
    gains: Mapping[str, str],
    linearize: bool,
    chunk: int,
    correct: bool,
    box: Any = None,
    kv: Any = None,
) -> SweepResult:
    """:func:`sweep` without its deadline, its arguments checked."""
    from .model.gains import check_positive
    from .sweeps.evaluate import evaluate
    from .sweeps.prepare import is_kv_name, prepare, spot_statuses
    from .sweeps.run import RobustColumns, spot_indices

    if not isinstance(system, System):
        system = load(system)
    names = [nm for nm, _ in axes]
    params = {str(s) for s in system.params}
    for nm in names:
        if nm not in params and nm not in system.gain_names and not is_kv_name(nm):
            raise UsageError(
                f"grid: expected the name of a parameter ({', '.join(str(p) for p in system.params) or '-'}), a gain"
                f" ({', '.join(system.gain_names) or '-'}) or Kv / Kv[i,j] of {system.name}, got {nm!r}"
            )
        if names.count(nm) > 1:
            raise UsageError(f"grid: expected each name once, got {nm!r} {names.count(nm)} times")
        if nm in gains:
            raise UsageError(f"grid: {nm!r} is both swept and fixed by gains=; expected one of them")
        if nm == "Kv" and kv is not None:  # Kv = x I would replace kv= whole (Kv[i,j] keeps its other entries)
            raise UsageError("grid: 'Kv' is both swept and fixed by kv=; expected one of them")
    mesh = np.meshgrid(*[v for _, v in axes], indexing="ij")
    values = {nm: m.ravel() for nm, m in zip(names, mesh, strict=True)}
    total = len(values[names[0]])
    swept_params = [nm for nm in names if nm in params]
    model = prepare(
        system.spec, names, set_=dict(system.overrides),
        gains=dict(gains), linearize=linearize,
        first_point={nm: float(values[nm][0]) for nm in names}, correct=correct, kv=kv, naming=API,
        # A file's system is rebuilt from its spec when parameters are swept; one from
        # System.from_sympy has no spec to rebuild (its spec.M is empty): prepare refuses.
        system=None if swept_params and system.spec.M else system,
    )
    for g in model.swept_gains:
        check_positive(g, values[g], f"grid {g}")
    robust = RobustColumns(model, box, naming=API) if box is not None else None
    spots = spot_indices(total, 3) if model.spot_ids else ()
    spot_status = {}
    for ix in spots:
        st = spot_statuses(model, {nm: float(values[nm][ix]) for nm in names})
        if st:
            spot_status[ix] = st
    parts: list[list[Any]] = []
    for start in range(0, total, chunk):
        idx = np.arange(start, min(total, start + chunk), dtype=np.int64)
        local = {ix: st for ix, st in spot_status.items() if idx[0] <= ix <= idx[-1]}
        cols = evaluate(model, idx, {nm: v[idx] for nm, v in values.items()}, local)
        parts.append(cols if robust is None else [*cols, *robust.columns(cols)])
    out: dict[str, np.ndarray] = {}
    flags: set[str] = set()
    for j, col in enumerate(parts[0]):
        if col.kind == "cat":
            out[col.name] = np.array([t for p in parts for t in p[j].texts()], dtype=object)
        elif col.kind == "tri":
            table = np.array([None, False, True], dtype=object)
            out[col.name] = np.concatenate([table[np.asarray(p[j].values, dtype=np.int64) + 1] for p in parts])
            flags.add(col.name)
        else:
            out[col.name] = np.concatenate([p[j].values for p in parts])
    return SweepResult(system.name, out, frozenset(flags))


def tune(
    system: System | str | Path,
    *,
    correct: bool = False,
    free_correction: bool = False,
    kv_form: str = "scalar",
    free: Mapping[str, tuple[float, float]] | None = None,
    k_max: float | None = None,
    k_min: float | None = None,
    kv_min: float = 0.01,
    kv_max: float = 100.0,
    c_max: float | None = None,
    margin: float = 1e-3,
    objective: str = "decay",
    sigma_min: float | None = None,
    effort_max: float | None = None,
    perturb: Mapping[str, Any] | Sequence[str] | None = None,
    actuator_gain: Any = None,
    samples: int = 64,
    deadline: float | None = DEFAULT_DEADLINE,
) -> Any:
    """Tune the gains and Kv for the largest decay rate, as ``idapbc tune`` does (docs/method.md, "Tuning").

    Parameters
    ----------
    system
        From :func:`load` (a path is loaded first); the tuned copy of its file is checked.
    correct, free_correction, kv_form, k_max, k_min, kv_min, kv_max, c_max, margin, objective, sigma_min
        As the options of ``idapbc tune`` (``kv_form``: scalar, diagonal or full;
        ``objective``: decay or damping).
    effort_max
        Bound on the tuned design's effort, the peak ``|u - u*|`` per unit initial offset
        (check's effort figure, largest over inputs and coordinates), held inside the search;
        None: no bound.
    free
        Parameter name -> ``(low, high)``: parameters of the file to search.
    perturb, actuator_gain, samples
        The uncertainty box, as for :func:`check` (``samples``: Sobol points besides the
        vertices, 64 by default): maximize the worst-case decay rate over it; the result's
        ``robust`` holds the worst case beside the nominal decay rate.
    deadline
        Seconds the whole call may take; None or 0: no deadline.

    Returns
    -------
    TuneResult
        ``str()`` is the text report; ``tuned`` the verified design (None when no
        candidate passes check), ``start`` the starting one, ``yaml`` the tuned file.

    Raises
    ------
    DeadlineExpired
        When the deadline ran out (the search ends without an answer).
    """
    from .design.tune import KvForm, TuneObjective, TuneOptions, parse_free, tune_system

    seconds = check_deadline(deadline, "deadline=")
    try:
        form = KvForm(kv_form)
    except ValueError:
        raise UsageError(f"kv_form={kv_form!r}: expected scalar, diagonal or full") from None
    try:
        obj = TuneObjective(objective)
    except ValueError:
        raise UsageError(f"objective={objective!r}: expected decay or damping") from None
    try:
        texts = [f"{k}={float(a)!r}:{float(b)!r}" for k, (a, b) in (free or {}).items()]
    except (TypeError, ValueError):
        raise UsageError(f"free={free!r}: expected parameter name -> (low, high) numbers") from None
    spans = parse_free(texts, "free:")
    box = _box(perturb, actuator_gain, samples)

    def job() -> Any:
        built = system if isinstance(system, System) else load(system, deadline=None)
        opts = TuneOptions(
            correct=correct, free_correction=free_correction, kv_form=form, free=spans, k_max=k_max,
            k_min=k_min, kv_min=kv_min, kv_max=kv_max, c_max=c_max, margin=margin, objective=obj,
            sigma_min=sigma_min, set=dict(built.overrides), box=box, naming=API, effort_max=effort_max,
        )
        return tune_system(built, opts)

    return run(job, seconds)


def _given_gains(gains: Any) -> dict[str, Any]:
    """``gains=`` as check takes it: numbers as their text, expression text and sympy numbers as they are."""
    return {k: (v if not isinstance(v, int | float) else _text(v)) for k, v in _mapping(gains, "gains").items()}


def _numbers(value: Any, what: str) -> dict[str, float]:
    """``value`` (None or a mapping coordinate name -> finite number) as floats."""
    out = {}
    for k, v in _mapping(value, what).items():
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating) or not math.isfinite(float(v)):
            raise UsageError(f"{what}[{k!r}]: expected a finite number, got {_found(v)}")
        out[k] = float(v)
    return out


def linearize(
    system: System | str | Path,
    gains: Mapping[str, Any] | None = None,
    *,
    set: Mapping[str, Any] | None = None,  # noqa: A002 - the CLI's --set
    kv: Any = None,
    correct: bool = False,
    lmi: bool = False,
    objective: str = "min-gain",
    k_max: float | None = None,
    deadline: float | None = DEFAULT_DEADLINE,
) -> Any:
    """The design linearized at ``(q_d, 0)`` as numpy arrays (and ``control.StateSpace`` objects).

    The matrices are check's (docs/method.md, "Linearized closed loop" and
    "Closed-loop figures"), written in the state ``x = (q - q_d, qdot)``:
    ``x' = A_cl x``, the open loop ``x' = A_open x + B du`` and the equivalent
    feedback ``u ~ u* - K x``, with ``A_cl = A_open - B K``.

    Parameters
    ----------
    system
        From :func:`load` or ``System.from_sympy`` (a path is loaded first).
    gains, set, kv, correct, lmi, objective, k_max
        As for :func:`check` (the same code reads them): the gains (default: the file's,
        else check's probe, which ``lmi``, ``objective`` and ``k_max`` choose), parameter
        overrides, the damping gain instead of the system's, and the corrected law
        ``u - C (q - q_d)``.
    deadline
        Seconds the whole call may take; None or 0: no deadline.

    Returns
    -------
    LinearModel
        ``A_cl``, ``A_open``, ``B``, ``K`` (read-only arrays, state order
        ``(q - q_d, qdot)``), ``eigenvalues``, ``verdict``, ``modes`` (named undamped
        modes when marginal); with python-control installed ``closed_loop``,
        ``open_loop`` and ``loop`` (``K (sI - A_open)^-1 B``) are ``control.StateSpace``.

    Raises
    ------
    NotLinearizable
        When check finds no linearization (a failed model check, no admissible gain, ...).
    DeadlineExpired
        When the deadline ran out.
    """
    from .analysis.linear import linear_model
    from .model.gains import with_damping

    seconds = check_deadline(deadline, "deadline=")
    design = _design(system, set, gains, lmi=lmi, objective=objective, k_max=k_max, correct=correct, kv=kv)

    def job() -> Any:
        built = design.build()  # in the one worker, under the one deadline
        res = check_system(built, design.options(built, margins=False))
        return linear_model(with_damping(built, kv, "kv="), res)

    return run(job, seconds)


def simulate(
    system: System | str | Path,
    gains: Mapping[str, Any] | None = None,
    *,
    q0: Mapping[str, float] | None = None,
    p0: Mapping[str, float] | None = None,
    horizon: float = 10.0,
    samples: int = 2001,
    kv: Any = None,
    correct: bool = False,
    deadline: float | None = DEFAULT_DEADLINE,
) -> Any:
    """Integrate the plant (1) under the law (3), as ``idapbc simulate`` does.

    Parameters
    ----------
    system
        From :func:`load` (a path is loaded first).
    gains
        Gain values (default: the file's ``gains:``, else check's probe; with the
        correction, the corrected design's probe).
    q0
        Initial coordinates by name; the others start at q_d.  None (or empty):
        q_d + 0.02 in each coordinate.
    p0
        Initial momenta by coordinate name (default 0).
    horizon
        Simulated seconds (the command's ``--t``).
    samples
        Output samples (at least 2).
    kv, correct
        As for :func:`check`.
    deadline
        Seconds the whole call may take; None or 0: no deadline.

    Returns
    -------
    Simulation
        ``result`` (the summary: ``as_dict()`` is ``idapbc simulate --json``), and the
        samples ``t``, ``x`` (``q``, ``p``) and ``u`` as read-only arrays.
    """
    from .design.runs import prepare_simulation, run_simulation
    from .model.gains import with_damping

    seconds = check_deadline(deadline, "deadline=")
    system = _path_or_system(system)
    given = _given_gains(gains)
    T = _positive(horizon, "horizon")
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 2:
        raise UsageError(f"samples: expected a whole number >= 2, got {_found(samples)}")
    start, momenta = _numbers(q0, "q0"), _numbers(p0, "p0")
    corrected = _flag(correct, "correct")

    def job() -> Any:
        built = with_damping(system if isinstance(system, System) else load_system(system), kv, "kv=")
        setup = prepare_simulation(
            built, given, correct=corrected, q0=start, p0=momenta, q0_label="q0=", p0_label="p0=", naming=API
        )
        return run_simulation(built, setup, T, samples=int(samples))[0]

    return run(job, seconds)


def region(
    system: System | str | Path,
    gains: Mapping[str, Any] | None = None,
    *,
    grid: Mapping[str, Any] | Sequence[str] | None = None,
    p0: Mapping[str, float] | None = None,
    horizon: float | None = None,
    u_max: float | None = None,
    kv: Any = None,
    correct: bool = False,
    deadline: float | None = 120.0,
) -> Any:
    """Map where the nonlinear closed loop converges, as ``idapbc region`` does.

    Parameters
    ----------
    system
        From :func:`load` (a path is loaded first).
    gains, kv, correct
        As for :func:`simulate`.
    grid
        One or two coordinates: a mapping name -> values, or grid texts
        ``"q1=-1:1:41"``; default the first two coordinates over q_d +- 1, 41 points each.
    p0
        Initial momenta by coordinate name (default 0).
    horizon
        Seconds per start (default: ten time constants of the linearization, at most 300 s).
    u_max
        Saturate each input to ``[-u_max, u_max]``.
    deadline
        Seconds the whole call may take (120 as the command); None or 0: no deadline.

    Returns
    -------
    RegionResult
        ``converged_fraction``, ``outcomes``, ``t_converge``, ``peak_u``, ``lyapunov``;
        ``str()`` is the command's text.
    """
    from .design.runs import region_of
    from .model.gains import with_damping

    seconds = check_deadline(deadline, "deadline=")
    system = _path_or_system(system)
    given = _given_gains(gains)
    axes = None if grid is None else [(a, tuple(float(x) for x in v)) for a, v in _axes(grid)]
    T = None if horizon is None else _positive(horizon, "horizon")
    U = None if u_max is None else _positive(u_max, "u_max")
    momenta = _numbers(p0, "p0")
    corrected = _flag(correct, "correct")

    def job() -> Any:
        built = with_damping(system if isinstance(system, System) else load_system(system), kv, "kv=")
        from .base.errors import display_path

        file = display_path(built.spec.path) if built.spec.path else built.name
        return region_of(
            built, given, file=file, correct=corrected, axes=axes, p0=momenta, horizon=T, u_max=U, p0_label="p0=",
            grid_label="grid=", naming=API,
        )  # fmt: skip

    return run(job, seconds)
