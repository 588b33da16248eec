"""Benchmark: sweep output, CSV against Parquet (issue 22 item 4, "sweep output size").

Run as ``python bench/bench_sweep_output.py`` (``--quick`` for 10^5 points).  The sweep is
the Pendubot one-gain design, ``sweep --correct --linearize`` over k log-spaced in
[1e2, 1e4] x X0 in [26, 126] (1000 x 1000 = 10^6 points).  k stops at 1e4: above it many
points are marginal in float and their eigenvalues are re-decided with mpmath at 50
digits (about 5 ms each), which would measure that, not the output.  It prints, each the
median of 3 runs in this one process:

(a) the numeric stage (``evaluate`` on 65536-point chunks, no output), points/s;
(b) writing the same evaluated chunks to a file: the CSV writer (and, for comparison, the
    CSV writer as it was before this change: every float column sorted by np.unique per
    4096-row slice), the Parquet writer (zstd, one row group per chunk): seconds, points/s
    and the file's size;
(c) whole sweeps end to end (``run_sweep`` with ``-o FILE``: preparation, evaluation,
    writing, the CSV's sidecar), points/s and size, for CSV and Parquet.
"""

from __future__ import annotations

import argparse
import importlib
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from idapbc_cli.model.spec import load_spec  # noqa: E402
from idapbc_cli.sweeps import points as pts  # noqa: E402
from idapbc_cli.sweeps import writers as wr  # noqa: E402

sw = importlib.import_module("idapbc_cli.sweeps.run")

PENDUBOT = ROOT / "systems" / "pendubot.yaml"
REPEATS = 3


def grids(side: int) -> tuple[pts.Grid, pts.Grid]:
    return pts.parse_grid(f"k=100:10000:{side}:log"), pts.parse_grid(f"X0=26:126:{side}")


def evaluated(side: int) -> tuple[list[list[wr.Column]], float]:
    """The evaluated chunks of the sweep, and the median points/s of the numeric stage."""
    src = pts.GridPoints(grids(side))
    first = {k: float(v[0]) for k, v in src.at(np.array([0])).items()}
    model = sw.prepare(load_spec(PENDUBOT), src.names, first_point=first, correct=True, linearize=True)
    rates = []
    chunks: list[list[wr.Column]] = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        chunks = [sw.evaluate(model, idx, vals) for idx, vals in src.chunks((0, 1), sw.DEFAULT_CHUNK)]
        rates.append(src.total / (time.perf_counter() - t))
    return chunks, statistics.median(rates)


def _old_float_texts(vals: np.ndarray) -> list[str]:
    """The float formatting before this change (np.unique on every slice)."""
    n = len(vals)
    if n > 64:
        uniq, inv = np.unique(vals, return_inverse=True)
        if len(uniq) * 4 < n:
            table = np.array([repr(v) if v == v else "" for v in uniq.tolist()], dtype=object)
            return list(table[inv].tolist())
    if not np.isnan(vals).any():
        return list(map(float.__repr__, vals.tolist()))
    return [repr(v) if v == v else "" for v in vals.tolist()]


def _old_rows(self: Any, cols: Sequence[wr.Column]) -> None:
    N = len(cols[0].values)
    for s in range(0, N, 4096):
        part = [wr._csv_cells(wr.Column(c.name, c.kind, c.values[s : s + 4096], c.cats)) for c in cols]
        if self._plain:
            self.out.write("".join(f"{line}\n" for line in map(",".join, zip(*part, strict=True))))
        else:
            self._w.writerows(zip(*part, strict=True))


def write_csv(chunks: list[list[wr.Column]], path: Path) -> None:
    with open(path, "w", encoding="utf-8", newline="") as fh:
        w = wr.CsvWriter(fh, [c.name for c in chunks[0]])
        w.begin({})
        for cols in chunks:
            w.rows(cols)
        w.end({})


def write_old_csv(chunks: list[list[wr.Column]], path: Path) -> None:
    saved = (wr._float_texts, wr._few_values, wr.CsvWriter._rows)
    wr._float_texts, wr._few_values, wr.CsvWriter._rows = _old_float_texts, lambda c: c, _old_rows  # type: ignore[assignment]
    try:
        write_csv(chunks, path)
    finally:
        wr._float_texts, wr._few_values, wr.CsvWriter._rows = saved  # type: ignore[assignment]


def write_parquet(chunks: list[list[wr.Column]], path: Path) -> None:
    from idapbc_cli.sweeps.parquet import ParquetWriter

    with open(path, "wb") as fh:
        w = ParquetWriter(fh, [c.name for c in chunks[0]])
        w.begin({"schema": wr.SCHEMA})
        for cols in chunks:
            w.rows(cols)
        w.end({})


def timed(job: Callable[[], Any]) -> float:
    """The median wall time of ``REPEATS`` runs of ``job``."""
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        job()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def end_to_end(side: int, fmt: wr.Format, path: Path) -> float:
    req = sw.SweepRequest(path=PENDUBOT, grids=grids(side), fmt=fmt, output=path, spot=0, correct=True, linearize=True)
    return timed(lambda: sw.run_sweep(req))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10^5 points instead of 10^6")
    args = ap.parse_args(argv)
    side = 316 if args.quick else 1000
    n = side * side
    import pyarrow  # noqa: F401  (imported before timing: its import is not the writer's time)

    print(f"Pendubot, one gain, sweep --correct --linearize: k (log, 1e2..1e4) x X0 (26..126), {n:,d} points")
    print(f"median of {REPEATS} runs each; load average at start {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    chunks, rate = evaluated(side)
    print(f"(a) numeric stage (evaluate, no output)      {rate:>10.3g} points/s")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        print("(b) writing the evaluated chunks to a file      seconds     points/s        size")
        for label, job, path in (
            ("CSV writer", write_csv, d / "w.csv"),
            ("CSV writer before this change", write_old_csv, d / "old.csv"),
            ("Parquet writer (zstd)", write_parquet, d / "w.parquet"),
        ):
            t = timed(lambda job=job, path=path: job(chunks, path))
            print(f"    {label:<40} {t:>8.2f} {n / t:>12.3g} {path.stat().st_size / 1e6:>8.1f} MB")
        same = (d / "w.csv").read_bytes() == (d / "old.csv").read_bytes()
        print(f"    CSV bytes identical to the writer before this change: {same}")
        chunks.clear()  # free the evaluated chunks before the whole sweeps
        print("(c) whole sweep, -o FILE (prepare, evaluate, write)   points/s        size")
        for fmt in (wr.Format.CSV, wr.Format.PARQUET):
            path = d / f"e2e.{fmt.value}"
            t = end_to_end(side, fmt, path)
            print(f"    {fmt.value:<40} {n / t:>12.3g} {path.stat().st_size / 1e6:>8.1f} MB   ({t:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
