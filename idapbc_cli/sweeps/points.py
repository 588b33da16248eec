"""Sweep points: the ``--grid`` and ``--points`` syntax, Cartesian products and shards.

This module owns which points a sweep evaluates and in which order: a grid is
``NAME=START:STOP:NUM[:log]``, several grids form a Cartesian product with the
*last* grid varying fastest, a point file is a CSV header of names and one
point per row, and ``--shard I/N`` takes the points with ``index % N == I``.
Points are produced chunk by chunk, so memory is bounded by the chunk size.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..base.errors import Position, UsageError
from ..base.naming import CLI, Naming

FloatArray = np.ndarray
#: Largest sweep accepted: about ten minutes of CSV output on a small machine.  Checked
#: before anything is allocated (a grid's values, an index array).
MAX_POINTS = 10**8
#: A parameter or gain, or an entry of the damping gain: ``Kv`` (m = 1, or Kv = x I) or ``Kv[i,j]`` (1-based).
_NAME = re.compile(r"^(?:[A-Za-z][A-Za-z0-9_]*|Kv\[[1-9][0-9]*,[1-9][0-9]*\])$")
GRID_SYNTAX = "expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log"

# ---------------------------------------------------------------------------
# Grids, point files, shards
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """One ``--grid NAME=START:STOP:NUM[:log]`` axis."""

    name: str
    start: float
    stop: float
    num: int
    log: bool = False

    def values(self) -> FloatArray:
        """The NUM values, endpoints exact (NUM = 1 gives START)."""
        if self.log:
            v = np.geomspace(self.start, self.stop, self.num)
        else:
            v = np.linspace(self.start, self.stop, self.num)
        v[0] = self.start
        if self.num > 1:
            v[-1] = self.stop
        return v

    def as_dict(self) -> dict[str, Any]:
        """JSON form ``{name, start, stop, num, log}``."""
        return {"name": self.name, "start": self.start, "stop": self.stop, "num": self.num, "log": self.log}

    def describe(self) -> str:
        """``k = 100..1e+05 (31 points, log)``."""
        kind = ", log" if self.log else ""
        return f"{self.name} = {self.start:.6g}..{self.stop:.6g} ({self.num} points{kind})"


def parse_grid(text: str, label: str = "--grid") -> Grid:
    """Parse ``NAME=START:STOP:NUM`` or ``NAME=START:STOP:NUM:log``.

    ``label`` names where the text came from in messages: ``--grid`` (the CLI), or
    ``grid`` (an entry of ``ip.sweep``'s ``grid``).

    Raises
    ------
    UsageError
        With the reason: malformed text, START/STOP not finite numbers, NUM not an
        integer >= 1, a fourth field other than ``log``, or a log grid with
        START <= 0 or STOP <= 0.
    """
    name, sep, rest = text.partition("=")
    name = name.strip()
    parts = rest.split(":")
    if not sep or not _NAME.match(name) or len(parts) not in (3, 4):
        raise UsageError(f"{label} {text!r}: {GRID_SYNTAX}")
    try:
        start, stop = float(parts[0]), float(parts[1])
    except ValueError:
        raise UsageError(
            f"{label} {text!r}: START and STOP must be numbers, got {parts[0].strip()!r} and {parts[1].strip()!r}"
        ) from None
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise UsageError(f"{label} {text!r}: START and STOP must be finite numbers")
    try:
        num = int(parts[2])
    except ValueError:
        num = 0
    if num < 1:
        raise UsageError(f"{label} {text!r}: NUM must be an integer >= 1, got {parts[2].strip()!r}")
    if num > MAX_POINTS:
        raise UsageError(f"{label} {text!r}: NUM = {num} points; at most {MAX_POINTS:.0e} are accepted")
    log = False
    if len(parts) == 4:
        if parts[3].strip() != "log":
            raise UsageError(
                f"{label} {text!r}: the fourth field must be 'log' (leave it out for a linear grid),"
                f" got {parts[3].strip()!r}"
            )
        if start <= 0 or stop <= 0:
            raise UsageError(f"{label} {text!r}: a log grid needs START > 0 and STOP > 0")
        log = True
    return Grid(name, start, stop, num, log)


def parse_shard(text: str) -> tuple[int, int]:
    """Parse ``--shard I/N`` (0-based I, ``0 <= I < N``)."""
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text)
    if not m:
        raise UsageError(f"--shard {text!r}: expected I/N with 0 <= I < N, e.g. 0/4")
    i, n = int(m.group(1)), int(m.group(2))
    if n < 1 or not 0 <= i < n:
        raise UsageError(f"--shard {text!r}: need 0 <= I < N (I is 0-based), got I = {i}, N = {n}")
    return i, n


def grid_size(sizes: Sequence[tuple[str, int]], naming: Naming = CLI) -> int:
    """The number of points of the Cartesian product of axes ``(name, number of values)``.

    Parameters
    ----------
    sizes
        Each swept name and its number of values, in the grid's order.
    naming
        How the message names the grid: ``--grid NAME=...:NUM`` per axis (the CLI), or
        ``grid NAME (NUM values)`` (``ip.sweep``; :mod:`idapbc_cli.base.naming`).

    Raises
    ------
    UsageError
        When the product has more than :data:`MAX_POINTS` points.
    """
    total = math.prod(num for _, num in sizes)
    if total > MAX_POINTS:
        if naming.cli:
            shown = " ".join(f"{naming('grid')} {name}=...:{num}" for name, num in sizes)
        else:
            shown = f"{naming('grid')} " + ", ".join(f"{name} ({num} values)" for name, num in sizes)
        raise UsageError(f"{shown}: the product has {total:.3g} points; at most {MAX_POINTS:.0e} are accepted")
    return total


Chunk = tuple[np.ndarray, dict[str, FloatArray]]


def shard_count(total: int, shard: tuple[int, int]) -> int:
    i, n = shard
    return max(0, (total - i + n - 1) // n)


class GridPoints:
    """The Cartesian product of grids, last grid fastest, generated chunk by chunk."""

    def __init__(self, grids: Sequence[Grid]) -> None:
        if not grids:
            raise UsageError("give at least one --grid NAME=START:STOP:NUM, or --points FILE")
        seen: set[str] = set()
        for g in grids:
            if g.name in seen:
                raise UsageError(f"--grid {g.name}: '{g.name}' is swept twice")
            seen.add(g.name)
        self.grids = tuple(grids)
        self.names = tuple(g.name for g in grids)
        self.total = grid_size([(g.name, g.num) for g in grids])
        self._values = [g.values() for g in grids]
        self._shape = tuple(g.num for g in grids)

    def describe(self) -> str:
        """One line naming the axes."""
        return " x ".join(g.describe() for g in self.grids)

    def source_dict(self) -> dict[str, Any]:
        """JSON form of the source."""
        return {"grid": [g.as_dict() for g in self.grids]}

    def at(self, index: np.ndarray) -> dict[str, FloatArray]:
        """Values of the points with the given global indices."""
        sub = np.unravel_index(index, self._shape)
        return {g.name: self._values[j][sub[j]] for j, g in enumerate(self.grids)}

    def chunks(self, shard: tuple[int, int], size: int) -> Iterator[Chunk]:
        """``(indices, values)`` of the shard's points, ``size`` at a time."""
        i, n = shard
        count = shard_count(self.total, shard)
        for start in range(0, count, size):
            pos = np.arange(start, min(count, start + size), dtype=np.int64)
            idx = i + n * pos
            yield idx, self.at(idx)


class CsvPoints:
    """``--points FILE``: a header of names, one point per row (read twice, never held)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.names, self.total = self._scan()

    def describe(self) -> str:
        """One line naming the file."""
        return f"{self.total} points from {self.path}"

    def source_dict(self) -> dict[str, Any]:
        """JSON form of the source."""
        return {"points": str(self.path)}

    def _open(self) -> IO[str]:
        try:
            return self.path.open(newline="", encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"--points {self.path}: cannot read file: {exc.strerror}") from None

    def _pos(self, line: int) -> Position:
        return Position(str(self.path), line, 1)

    def _rows(self, fh: IO[str]) -> Iterator[tuple[int, list[str]]]:
        reader = csv.reader(fh)
        for row in reader:
            if not row or all(not c.strip() for c in row):
                continue
            yield reader.line_num, row

    def _scan(self) -> tuple[tuple[str, ...], int]:
        with self._open() as fh:
            try:
                rows = self._rows(fh)
                first = next(rows, None)
                if first is None:
                    raise UsageError("--points: the file is empty; expected a header of names", self._pos(1))
                line, header = first
                names = tuple(h.strip() for h in header)
                for nm in names:
                    if not _NAME.match(nm):
                        raise UsageError(f"--points: header entry {nm!r} is not a name", self._pos(line))
                dup = [nm for k, nm in enumerate(names) if nm in names[:k]]
                if dup:
                    raise UsageError(f"--points: '{dup[0]}' appears twice in the header", self._pos(line))
                total = 0
                for line, row in rows:
                    self._parse_row(line, row, names)
                    total += 1
            except (csv.Error, UnicodeDecodeError) as exc:
                raise UsageError(f"--points: not a CSV file ({exc})", self._pos(1)) from None
        if total == 0:
            raise UsageError("--points: the file has a header but no points", self._pos(1))
        if total > MAX_POINTS:
            raise UsageError(f"--points: {total} points; at most {MAX_POINTS:.0e} are accepted", self._pos(1))
        return names, total

    def _parse_row(self, line: int, row: list[str], names: tuple[str, ...]) -> list[float]:
        if len(row) != len(names):
            raise UsageError(
                f"--points: the row has {len(row)} values, the header has {len(names)} names",
                self._pos(line),
            )
        out = []
        for nm, text in zip(names, row, strict=True):
            try:
                v = float(text)
            except ValueError:
                raise UsageError(f"--points: value {text.strip()!r} of '{nm}' is not a number", self._pos(line)) from None
            if not math.isfinite(v):
                raise UsageError(f"--points: value {text.strip()!r} of '{nm}' is not finite", self._pos(line))
            out.append(v)
        return out

    def chunks(self, shard: tuple[int, int], size: int) -> Iterator[Chunk]:
        """``(indices, values)`` of the shard's points, ``size`` at a time."""
        i, n = shard
        idx: list[int] = []
        vals: list[list[float]] = []

        def flush() -> Chunk:
            arr = np.array(vals, dtype=float).reshape(len(vals), len(self.names))
            return np.array(idx, dtype=np.int64), {nm: arr[:, j].copy() for j, nm in enumerate(self.names)}

        with self._open() as fh:
            rows = self._rows(fh)
            next(rows)
            for r, (line, row) in enumerate(rows):
                if r % n != i:
                    continue
                idx.append(r)
                vals.append(self._parse_row(line, row, self.names))
                if len(idx) == size:
                    yield flush()
                    idx, vals = [], []
        if idx:
            yield flush()


PointSource = GridPoints | CsvPoints


