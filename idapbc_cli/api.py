"""The Python API: ``import idapbc_cli as ip``.

This module owns the functions a notebook or script calls instead of the command
line: :func:`load` (a system file), :func:`check` (the full analysis of one
system, the same result ``idapbc check`` renders) and :func:`sweep` (the columns
of ``idapbc sweep`` as numpy arrays).  ``System.from_sympy`` builds a system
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
from .model.system import System
from .output import render as _render  # noqa: F401 - str() and Jupyter markdown of results

__all__ = ["check", "load", "sweep"]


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
    overrides = {k: _text(v) for k, v in (set or {}).items()}
    return run(lambda: load_system(path, overrides), seconds)


def check(
    system: System | str | Path,
    gains: Mapping[str, Any] | None = None,
    *,
    lmi: bool = False,
    objective: str = "min-gain",
    k_max: float | None = None,
    theorem_only: bool = False,
    scan: bool = False,
    scan_range: tuple[float, float] | None = None,
    linearize: bool = True,
    correct: bool = False,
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
    lmi, objective, k_max, theorem_only, scan, scan_range, linearize
        As the options of ``idapbc check`` (``objective``: min-gain, max-margin
        with ``k_max``, or feasible).
    correct
        Judge the corrected law u - C (q - q_d) (docs/method.md, "The exactness
        correction"); its verdict becomes the result's, and ``result.correction``
        holds C, beta_C, the bounds and the corrected linearization.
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
    if not isinstance(system, System):
        path = system
        try:
            system = load(path, deadline=seconds)
        except DeadlineExpired as exc:
            return out_of_time(*identity_of(path), exc.message)
    if objective not in ("min-gain", "max-margin", "feasible"):
        raise UsageError(f"objective={objective!r}: expected min-gain, max-margin or feasible")
    if objective == "max-margin" and k_max is None:
        raise UsageError("objective='max-margin' needs k_max (the bound on every gain)")
    given = {k: (v if not isinstance(v, int | float) else _text(v)) for k, v in (gains or {}).items()}
    opts = CheckOptions(
        set=dict(system.overrides), gains=given, force_lmi=lmi, objective=objective, k_max=k_max,
        theorem_only=theorem_only, scan=scan, scan_range=scan_range, linearize=linearize, correct=correct,
        gain_label="gains=", kv=kv, kv_label="kv=",
        thresholds=Thresholds(slow_decay_factor, min_damping).validated("slow_decay_factor=", "min_damping="),
    )
    built = system
    try:
        return run(lambda: check_system(built, opts), seconds)
    except DeadlineExpired as exc:
        return out_of_time(built.spec.path, built.name, built.n, built.m, built.gain_names, exc.message)


def _axes(grid: Mapping[str, Any] | Sequence[str]) -> list[tuple[str, np.ndarray]]:
    from .sweeps.points import parse_grid

    if isinstance(grid, Mapping):
        return [(str(k), np.atleast_1d(np.asarray(v, dtype=float))) for k, v in grid.items()]
    return [(g.name, g.values()) for g in (parse_grid(text) for text in grid)]


def sweep(
    system: System | str | Path,
    grid: Mapping[str, Any] | Sequence[str],
    *,
    gains: Mapping[str, Any] | None = None,
    linearize: bool = False,
    chunk: int = 65536,
    correct: bool = False,
    kv: Any = None,
    deadline: float | None = DEFAULT_DEADLINE,
) -> dict[str, np.ndarray]:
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
    kv
        A fixed damping gain instead of the system's, as :func:`check` takes it.
        To sweep Kv, put ``"Kv"`` (Kv = x I) or ``"Kv[i,j]"`` in ``grid`` (with
        ``linearize=True``).
    deadline
        Seconds the whole sweep may take; None or 0: no deadline.

    Returns
    -------
    dict of str to numpy.ndarray
        One array per column of ``idapbc sweep`` (``index``, the swept names,
        ``verdict``, ``reason``, ``feasible``, ...): floats (NaN where missing),
        integers, or objects (text, and True/False/None for yes/no columns).

    Raises
    ------
    DeadlineExpired
        When the deadline ran out (naming the step).
    """
    seconds = check_deadline(deadline, "deadline=")
    return run(
        lambda: _sweep(system, grid, gains=gains, linearize=linearize, chunk=chunk, correct=correct, kv=kv), seconds
    )


def _sweep(
    system: System | str | Path,
    grid: Mapping[str, Any] | Sequence[str],
    *,
    gains: Mapping[str, Any] | None,
    linearize: bool,
    chunk: int,
    correct: bool,
    kv: Any = None,
) -> dict[str, np.ndarray]:
    """:func:`sweep` without its deadline."""
    from .model.gains import check_positive
    from .sweeps.evaluate import evaluate
    from .sweeps.prepare import prepare, spot_statuses
    from .sweeps.run import spot_indices

    if not isinstance(system, System):
        system = load(system)
    axes = _axes(grid)
    if not axes:
        raise UsageError("grid: expected at least one name")
    names = [nm for nm, _ in axes]
    mesh = np.meshgrid(*[v for _, v in axes], indexing="ij")
    values = {nm: m.ravel() for nm, m in zip(names, mesh, strict=True)}
    total = len(values[names[0]])
    params = {str(s) for s in system.params}
    swept_params = [nm for nm in names if nm in params]
    model = prepare(
        system.spec, names, set_=dict(system.overrides),
        gains={k: _text(v) for k, v in (gains or {}).items()}, linearize=linearize,
        first_point={nm: float(values[nm][0]) for nm in names}, correct=correct, kv=kv,
        # A file's system is rebuilt from its spec when parameters are swept; one from
        # System.from_sympy has no spec to rebuild (its spec.M is empty): prepare refuses.
        system=None if swept_params and system.spec.M else system,
    )
    for g in model.swept_gains:
        check_positive(g, values[g], f"grid {g}")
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
        parts.append(evaluate(model, idx, {nm: v[idx] for nm, v in values.items()}, local))
    out: dict[str, np.ndarray] = {}
    for j, col in enumerate(parts[0]):
        if col.kind == "cat":
            out[col.name] = np.array([t for p in parts for t in p[j].texts()], dtype=object)
        elif col.kind == "tri":
            table = np.array([None, False, True], dtype=object)
            out[col.name] = np.concatenate([table[np.asarray(p[j].values, dtype=np.int64) + 1] for p in parts])
        else:
            out[col.name] = np.concatenate([p[j].values for p in parts])
    return out
