"""``idapbc sweep``: condition (8) over many parameter and gain values.

This module owns the orchestration of a sweep (:func:`run_sweep`): points in
shards, chunk by chunk, into a writer, with the summary and the points that fall
short of ``--require``.  Preparation is :mod:`idapbc_cli.sweeps.prepare` and the
evaluation of a chunk :mod:`idapbc_cli.sweeps.evaluate`.  The points themselves (grids, point files,
shards) are :mod:`idapbc_cli.sweeps.points`; the output (columns, writers, summaries,
atomic files) is :mod:`idapbc_cli.sweeps.writers`; joining shards is
:mod:`idapbc_cli.sweeps.merge`.

Ordering and sharding
    Grid points are the Cartesian product of the ``--grid`` options, the *last*
    grid varying fastest; a point file is read in row order.  Rows carry the
    global 0-based point ``index``; ``--shard I/N`` evaluates the points with
    ``index % N == I``, and :func:`idapbc_cli.sweeps.merge.merge` joins shard outputs back in index order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..analysis.model_checks import CheckStatus
from ..analysis.performance import Thresholds
from ..base.errors import UsageError, display_path
from ..base.exact import REL_TOL
from ..base.naming import CLI, Naming
from .evaluate import LIN_VERDICTS, column_names, evaluate, linearize_points
from .points import CsvPoints, Grid, GridPoints, PointSource, shard_count
from .prepare import DEFAULT_CHUNK, SweepModel, prepare, spot_statuses
from .writers import (
    SCHEMA,
    SHOWN_FAILURES,
    WRITERS,
    Column,
    Failure,
    Failures,
    Format,
    Require,
    Summary,
    atomic_output,
    remove_stale,
    shortfalls,
    sidecar_doc,
    sidecar_target,
    summary_line,
    sweep_identity,
    write_sidecar,
)

__all__ = [
    "DEFAULT_CHUNK",
    "LIN_VERDICTS",
    "SweepModel",
    "SweepOutcome",
    "SweepRequest",
    "linearize_points",
    "RobustColumns",
    "ROBUST_COLUMNS",
    "evaluate",
    "prepare",
    "render_outcome",
    "run_sweep",
]


# ---------------------------------------------------------------------------
# Orchestration
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepRequest:
    """What ``idapbc sweep`` was asked to do."""

    path: Path
    grids: tuple[Grid, ...] = ()
    points: Path | None = None
    set_: Mapping[str, str] = field(default_factory=dict)
    gains: Mapping[str, str] = field(default_factory=dict)
    linearize: bool = False
    fmt: Format = Format.CSV
    output: Path | None = None
    shard: tuple[int, int] = (0, 1)
    require: Require | None = None
    chunk: int = DEFAULT_CHUNK
    spot: int = 3
    correct: bool = False
    #: ``--perturb`` / ``--actuator-gain``: every point's design judged on the sampled box
    #: (docs/method.md, "Robustness"); only gains may be swept then.
    box: Any = None
    #: ``--slow-decay-factor`` and ``--min-damping`` (the warnings of the linearized points).
    thresholds: Thresholds = field(default_factory=Thresholds)


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep did: the summary and the points that fell short of ``--require``."""

    system: str
    total: int
    evaluated: int
    summary: dict[str, Any]
    failures: tuple[Failure, ...]
    failure_count: int
    output: Path | None
    spot_points: tuple[int, ...]


def _source(req: SweepRequest) -> PointSource:
    if req.grids and req.points is not None:
        raise UsageError("give --grid or --points, not both")
    if req.points is not None:
        return CsvPoints(req.points)
    return GridPoints(req.grids)


def spot_indices(total: int, count: int) -> tuple[int, ...]:
    if count <= 0 or total <= 0:
        return ()
    if count == 1:
        return (0,)
    picks = {round(k * (total - 1) / (count - 1)) for k in range(count)}
    return tuple(sorted(picks))


def _meta(req: SweepRequest, model: SweepModel, source: PointSource) -> dict[str, Any]:
    return {
        "schema": SCHEMA,
        "system": model.system.name,
        "file": str(req.path),
        "swept": list(model.names),
        "source": source.source_dict(),
        "description": source.describe(),
        "points": source.total,
        "fixed": {**dict(model.fixed), **dict(model.fixed_gains)},
        "linearize": model.linearize,
        "corrected": model.corrected,
        "correction": None if model.correction is None else model.correction.value,
        "tolerance": REL_TOL,
        "checks": [p.as_dict() for p in model.plans],
        "columns": column_names(model) + (list(ROBUST_COLUMNS) if req.box is not None else []),
        "sweep": sweep_identity(
            req.path, source.source_dict(), req.points, {"set": dict(req.set_), "gains": dict(req.gains),
            "linearize": req.linearize, "spot": req.spot, "correct": req.correct, **_box_identity(req.box),
            **({} if req.thresholds == Thresholds() else {"thresholds": req.thresholds.as_dict()})},
            req.shard, source.total,
            shard_count(source.total, req.shard),
        ),  # fmt: skip
    }


def run_sweep(req: SweepRequest, *, progress: Callable[[int, int], None] | None = None,
              stdout: IO[str] | None = None) -> SweepOutcome:
    """Run a sweep end to end: prepare, evaluate chunk by chunk, stream the output.

    Parameters
    ----------
    req
        The request (grids or a point file, output, shard, ...).
    progress
        Called with ``(points done, points in this shard)`` after each chunk.
    stdout
        Where the output goes without ``req.output`` (default ``sys.stdout``).

    Returns
    -------
    SweepOutcome

    Raises
    ------
    IdapbcError
        For invalid input (exit code 2); the output file is then not created.
    """
    from ..model.spec import load_spec

    if req.chunk < 1:
        raise UsageError(f"--chunk {req.chunk}: expected a positive number of points")
    if req.fmt is Format.PARQUET:
        from .parquet import arrow

        arrow("--format parquet")
        if req.output is None:
            raise UsageError("--format parquet writes a binary file: give -o FILE")
    source = _source(req)
    spec = load_spec(req.path)
    first = next(_values_at(source, [0]))[1]
    model = prepare(spec, source.names, set_=req.set_, gains=req.gains, linearize=req.linearize, first_point=first,
                    correct=req.correct, thresholds=req.thresholds)
    _check_swept_gains(model, source, req)
    robust = RobustColumns(model, req.box) if req.box is not None else None
    total = source.total
    mine = shard_count(total, req.shard)
    spots = spot_indices(total, req.spot) if model.spot_ids else ()
    spots_mine = [ix for ix in spots if ix % req.shard[1] == req.shard[0]]
    spot_status: dict[int, Mapping[tuple[str, int], CheckStatus]] = {}
    if spots_mine:
        for ix, point in _values_at(source, spots_mine):
            st = model.template if ix == 0 and model.template is not None else spot_statuses(model, point)
            if st:
                spot_status[ix] = st
    summary = Summary()
    failures = Failures()
    columns = column_names(model) + (list(ROBUST_COLUMNS) if robust is not None else [])
    done = 0
    meta = _meta(req, model, source)
    side = sidecar_target(req.output) if req.fmt is Format.CSV else None
    writer: Any
    with _open_output(req, stdout, side) as out:
        if req.fmt is Format.PARQUET:
            from .parquet import ParquetWriter

            writer = ParquetWriter(out, columns)
        else:
            writer = WRITERS[req.fmt](out, columns)
        writer.begin(meta)
        for idx, vals in source.chunks(req.shard, req.chunk):
            local = {ix: st for ix, st in spot_status.items() if idx[0] <= ix <= idx[-1]}
            cols = evaluate(model, idx, vals, local)
            if robust is not None:
                cols = [*cols, *robust.columns(cols)]
            writer.rows(cols)
            summary.add_columns(cols)
            if req.require is not None:
                _collect(cols, model, req.require, failures)
            done += len(idx)
            if progress is not None:
                progress(done, mine)
        if req.fmt is Format.PARQUET and done == 0:  # a shard without points: the columns' types still
            idx, vals = next(source.chunks((0, 1), 1))
            head = evaluate(model, idx, vals, {})
            writer.rows([_empty(c) for c in (head if robust is None else [*head, *robust.columns(head)])])
        writer.end(summary.as_dict())
    if side is not None:
        write_sidecar(side, sidecar_doc(meta["sweep"], writer.digest, writer.size, columns, meta["source"]))
    return SweepOutcome(
        system=model.system.name,
        total=total,
        evaluated=done,
        summary=summary.as_dict(),
        failures=tuple(failures.shown),
        failure_count=failures.count,
        output=req.output,
        spot_points=tuple(spots),
    )


def _box_identity(box: Any) -> dict[str, Any]:
    """The box in the sweep's identity (nothing without one, so other sweeps keep theirs)."""
    if box is None:
        return {}
    from ..analysis.robust import box_texts

    return {"box": list(box_texts(box)), "samples": box.samples}


#: The columns ``sweep --perturb`` adds: the worst max Re over the box and the sampled verdict.
ROBUST_COLUMNS = ("robust_worst_max_re", "robust")

#: Linearizations evaluated at a time (designs x box points).
_ROBUST_BATCH = 200_000


class RobustColumns:
    """Each point's design (its probe or given gains, its C) on the box, in batches of designs.

    The law is compiled once from the file's parameters, so only gains may be swept.
    """

    def __init__(self, model: SweepModel, box: Any, naming: Naming = CLI) -> None:
        from ..analysis import robust as rb

        what = f"{'sweep ' if naming.cli else ''}{naming('perturb')}/{naming('actuator_gain')}"
        not_gains = [nm for nm in model.names if nm not in model.swept_gains]
        if not_gains:
            raise UsageError(
                f"{what}: only gains may be swept ({', '.join(not_gains)} is a parameter;"
                " the law is compiled once from the file's values)"
            )
        if not model.linearize:
            raise UsageError(f"{what} need {naming('linearize')} (the design is judged at its probe)")
        self.rb = rb
        self.model = model
        self.loop = rb.compile_loop(model.system, perturb=[r.name for r in box.params], option=rb.box_option(box))
        for a in box.actuator:
            if a.index is not None and a.index >= self.loop.m:
                raise UsageError(f"{a.option}: input {a.index + 1} does not exist (the system has {self.loop.m})")
        self.theta, self.lam, _ = rb.box_points(self.loop, box)
        self.Kv = np.asarray(model.system.kv_floats(), dtype=float).reshape(1, self.loop.m, self.loop.m)

    def columns(self, cols: Sequence[Column]) -> list[Column]:
        by = {c.name: c.values for c in cols}
        N = len(by["index"])
        gains = np.stack([np.asarray(by[f"probe_{g}"], dtype=float) for g in self.loop.gains], axis=1)
        m, n = self.loop.m, self.loop.n
        if self.model.corrected:
            C = np.stack([np.asarray(by[f"C_{i + 1}_{j + 1}"], dtype=float) for i in range(m) for j in range(n)], axis=1)
        else:
            C = np.zeros((N, m * n))
        ok = np.isfinite(gains).all(axis=1) & np.isfinite(C).all(axis=1)
        worst = np.full(N, np.nan)
        passed = np.full(N, -1, dtype=np.int8)
        rows = np.flatnonzero(ok)
        step = max(1, _ROBUST_BATCH // max(1, self.theta.shape[0]))
        for a in range(0, rows.size, step):
            r = rows[a : a + step]
            design = self.rb.Design(gains[r], np.repeat(self.Kv, r.size, axis=0), C[r].reshape(r.size, m, n))
            st = self.rb.closed_loops(self.loop, design, self.theta, self.lam)
            worst[r] = np.max(st.max_re, axis=1)
            passed[r] = st.hurwitz.all(axis=1).astype(np.int8)
        worst = np.where(np.isinf(worst), np.nan, worst)
        return [Column("robust_worst_max_re", "float", worst), Column("robust", "tri", passed)]


def _open_output(req: SweepRequest, stdout: IO[str] | None, side: Path | None) -> Any:
    """The output stream: text, or binary for Parquet (which needs ``-o FILE``); a CSV's old
    sidecar ``side`` is removed just before the new CSV replaces the old one."""
    if req.fmt is Format.PARQUET:
        return atomic_output(req.output, binary=True)
    return atomic_output(req.output, stdout, before_replace=lambda: remove_stale(side))


def _empty(col: Column) -> Column:
    return Column(col.name, col.kind, col.values[:0], col.cats)


def _check_swept_gains(model: SweepModel, source: PointSource, req: SweepRequest) -> None:
    """Refuse swept gains that are not positive, naming the option they came from."""
    from ..model.gains import check_positive

    if not model.swept_gains:
        return
    if isinstance(source, GridPoints):
        for g in req.grids:
            if g.name in model.swept_gains:
                text = f"{g.name}={g.start:g}:{g.stop:g}:{g.num}" + (":log" if g.log else "")
                check_positive(g.name, g.values(), f"--grid {text}")
        return
    for _, chunk in source.chunks((0, 1), req.chunk):
        for name in model.swept_gains:
            check_positive(name, chunk[name], f"--points {req.points}")


def _values_at(source: PointSource, indices: Sequence[int]) -> Iterator[tuple[int, dict[str, float]]]:
    if isinstance(source, GridPoints):
        at = source.at(np.array(indices, dtype=np.int64))
        for k, ix in enumerate(indices):
            yield ix, {nm: float(v[k]) for nm, v in at.items()}
        return
    wanted = set(indices)
    for idx, chunk in source.chunks((0, 1), DEFAULT_CHUNK):
        for k, ix in enumerate(idx.tolist()):
            if ix in wanted:
                yield ix, {nm: float(v[k]) for nm, v in chunk.items()}


def _collect(cols: Sequence[Column], model: SweepModel, require: Require, failures: Failures) -> None:
    bad = np.flatnonzero(shortfalls(cols, require))
    if not bad.size:
        return
    failures.count += int(bad.size)
    room = SHOWN_FAILURES - len(failures.shown)
    if room <= 0:
        return
    by = {c.name: c for c in cols}
    swept = column_names(model)[1 : 1 + len(model.names)]
    verdicts, reasons = by["verdict"].texts(), by["reason"].texts()
    for k in bad[:room].tolist():
        f = by["feasible"].values[k]
        failures.shown.append(
            Failure(
                index=int(by["index"].values[k]),
                values=tuple((nm, float(by[col].values[k])) for nm, col in zip(model.names, swept, strict=True)),
                verdict=str(verdicts[k]),
                reason=str(reasons[k]),
                feasible=None if f < 0 else bool(f),
            )
        )


def render_outcome(outcome: SweepOutcome, shard: tuple[int, int]) -> str:
    """The summary printed on stderr after a sweep."""
    where = f" (shard {shard[0]}/{shard[1]}: {outcome.evaluated} of {outcome.total})" if shard[1] > 1 else ""
    text = f"{outcome.system}{where}: {summary_line(outcome.summary)}"
    if outcome.spot_points:
        text += f"\nspot checks with sympy at points {', '.join(map(str, outcome.spot_points))}"
    if outcome.output is not None:
        text += f"\nwrote {display_path(outcome.output)}"
    return text
