"""Sweep output: columns, the csv/json/md writers, summaries, ``--require`` and atomic files.

This module owns how evaluated sweep points become text: a chunk of points is
a list of typed :class:`Column` objects; a writer streams them (``begin`` once,
``rows`` per chunk, ``end`` once); :class:`Summary` counts verdicts the same
way from columns and from merged rows; :func:`atomic_output` makes ``-o FILE``
appear only when the output is complete.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..base.errors import UsageError

SCHEMA = "idapbc.sweep/1"
#: Rows formatted at a time when writing (bounds the Python objects alive at once).
_WRITE_SLICE = 4096
#: Failing points printed by ``--require``.
SHOWN_FAILURES = 20
STR_COLUMNS = frozenset(
    {"verdict", "reason", "case", "cases", "lmi", "linearization", "failed_check", "warnings", "unchecked"}
)

VERDICTS = ("pass", "fail", "inconclusive")


class Format(StrEnum):
    """Output formats of ``sweep``."""

    CSV = "csv"
    JSON = "json"
    MD = "md"


class Require(StrEnum):
    """What ``--require`` asks of every point."""

    FEASIBLE = "feasible"
    PASS = "pass"


@dataclass
class Column:
    """One output column of a chunk.

    ``kind`` is ``int``, ``float`` (NaN = missing), ``tri`` (int8: -1 missing,
    0 false, 1 true) or ``cat`` (integer codes into ``cats``, -1 missing).
    """

    name: str
    kind: str
    values: np.ndarray
    cats: tuple[str, ...] = ()

    def texts(self) -> list[str | None]:
        """A ``cat`` column as strings (None where missing)."""
        table = np.array([None, *self.cats], dtype=object)
        return list(table[np.asarray(self.values, dtype=np.int64) + 1].tolist())




# ---------------------------------------------------------------------------
# Writers
# ---------------------------------------------------------------------------


def _fmt_float(v: float) -> str:
    return repr(v) if v == v else ""


def _float_texts(vals: np.ndarray) -> list[str]:
    """``repr`` of each float ('' for NaN), formatting each distinct value once when few."""
    n = len(vals)
    if n > 64:
        uniq, inv = np.unique(vals, return_inverse=True)
        if len(uniq) * 4 < n:
            table = np.array([_fmt_float(v) for v in uniq.tolist()], dtype=object)
            return list(table[inv].tolist())
    if not np.isnan(vals).any():
        return list(map(float.__repr__, vals.tolist()))
    return [_fmt_float(v) for v in vals.tolist()]


def _csv_cells(col: Column) -> list[str]:
    vals = col.values
    if col.kind == "int":
        return list(map(str, vals.tolist()))
    if col.kind == "float":
        return _float_texts(vals)
    if col.kind == "tri":
        table = np.array(["", "false", "true"], dtype=object)
        return list(table[np.asarray(vals, dtype=np.int64) + 1].tolist())
    table = np.array(["", *col.cats], dtype=object)
    return list(table[np.asarray(vals, dtype=np.int64) + 1].tolist())


_CSV_SPECIAL = re.compile(r'[",\r\n]')
#: A cell a spreadsheet would take for a formula: its first character is one of these.
_FORMULA_START = frozenset("=+-@\t\r")
#: Number texts the writers produce (``repr`` of a float, an integer); these stay as they are.
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?|inf|nan)")


def csv_text(cell: str) -> str:
    """``cell`` as a CSV cell no spreadsheet runs as a formula (the one place that says so).

    A cell that starts with ``=``, ``+``, ``-``, ``@``, a tab or a carriage return and is
    not a number gets a leading ``'`` (OWASP's advice on CSV injection); numbers such as
    ``-1.5e-3`` and every other cell are returned unchanged.

    Parameters
    ----------
    cell
        The text of one cell.

    Returns
    -------
    str
    """
    if cell[:1] in _FORMULA_START and cell and not _NUMBER.fullmatch(cell):
        return "'" + cell
    return cell


def _json_cells(col: Column) -> list[Any]:
    vals = col.values
    if col.kind == "int":
        return [int(v) for v in vals.tolist()]
    if col.kind == "float":
        return [v if v == v else None for v in vals.tolist()]
    if col.kind == "tri":
        return [None if v < 0 else bool(v) for v in vals.tolist()]
    return col.texts()


def _md_cells(col: Column) -> list[str]:
    if col.kind == "float":
        return [f"{v:.6g}" if v == v else "" for v in col.values.tolist()]
    return _csv_cells(col)


def as_rows(cols: Sequence[Column]) -> list[dict[str, Any]]:
    """A chunk as one dict per point (the JSON row objects)."""
    cells = [_json_cells(c) for c in cols]
    names = [c.name for c in cols]
    return [dict(zip(names, r, strict=True)) for r in zip(*cells, strict=True)]


def _slice(col: Column, s: int) -> Column:
    return Column(col.name, col.kind, col.values[s : s + _WRITE_SLICE], col.cats)


# ---------------------------------------------------------------------------
# The identity of a sweep (what merge checks)
# ---------------------------------------------------------------------------

#: Fields of the identity line, in order: ``# idapbc.sweep/1 system=... source=... shard=I/N
#: total=T rows=R``.
IDENTITY_FIELDS = ("system", "source", "shard", "total", "rows")
#: The last line of a CSV output: ``# idapbc.sweep/1 digest=sha256:HEX``, the sha256 of
#: every byte before it (identity line, header, rows).
DIGEST_PREFIX = f"# {SCHEMA} digest="
_DIGEST = re.compile(r"sha256:[0-9a-f]{64}")


def digest_text(h: Any) -> str:
    """``sha256:HEX`` of a hashlib object (the form of every digest of a sweep output)."""
    return f"sha256:{h.hexdigest()}"


def is_digest(text: object) -> bool:
    """True when ``text`` has the form of a digest (``sha256:`` and 64 hex digits)."""
    return isinstance(text, str) and _DIGEST.fullmatch(text) is not None


class Digesting:
    """A text stream that hashes what it passes on (UTF-8 bytes): a CSV output's digest."""

    def __init__(self, out: IO[str], first: str = "") -> None:
        self.out = out
        self.hash = hashlib.sha256(first.encode("utf-8"))

    def write(self, text: str) -> int:
        """Hash ``text`` and write it."""
        self.hash.update(text.encode("utf-8"))
        return self.out.write(text)


class JsonDigest:
    """The digest of a JSON output: its metadata items and rows, as the writer prints them.

    Each metadata item is hashed as ``json.dumps(key): json.dumps(value)`` and each row as
    ``json.dumps(row)``, one per line, in document order, so a document read back with
    :func:`json.load` (key order kept) gives the same digest however it was re-indented.
    """

    def __init__(self) -> None:
        self.hash = hashlib.sha256()

    def meta(self, key: str, value: Any) -> str:
        """Hash one metadata item; return its text ``"key": value``."""
        text = f"{json.dumps(key)}: {json.dumps(value, allow_nan=False)}"
        self.hash.update(text.encode("utf-8") + b"\n")
        return text

    def row(self, row: Mapping[str, Any]) -> str:
        """Hash one row; return its text."""
        text = json.dumps(row, allow_nan=False)
        self.hash.update(text.encode("utf-8") + b"\n")
        return text

    def text(self) -> str:
        """``sha256:HEX``."""
        return digest_text(self.hash)


def sweep_identity(
    system_file: Path, source: Mapping[str, Any], source_file: Path | None,
    options: Mapping[str, Any], shard: tuple[int, int], total: int, rows: int,
) -> dict[str, str]:
    """The identity every shard of one sweep carries (and merge checks).

    ``system`` is the sha256 of the system file's bytes; ``source`` the sha256 of the
    grid (or of the point file's bytes) together with the options that change the
    rows (``--set``, ``--gain``, ``--linearize``, ``--spot-checks``); ``shard`` is
    ``I/N``, ``total`` the number of points of the whole sweep and ``rows`` the
    number of rows in this shard.
    """
    h = hashlib.sha256(json.dumps({"source": source, "options": options}, sort_keys=True).encode())
    if source_file is not None:
        h.update(_file_digest(source_file).encode())
    return {
        "system": _file_digest(system_file),
        "source": h.hexdigest(),
        "shard": f"{shard[0]}/{shard[1]}",
        "total": str(total),
        "rows": str(rows),
    }


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    try:
        with path.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 16), b""):
                h.update(block)
    except OSError as exc:
        raise UsageError(f"{path}: cannot read: {exc.strerror}") from None
    return h.hexdigest()


def identity_line(identity: Mapping[str, str]) -> str:
    """The CSV comment line ``# idapbc.sweep/1 system=... rows=R`` (no newline)."""
    return f"# {SCHEMA} " + " ".join(f"{k}={identity[k]}" for k in IDENTITY_FIELDS)


def parse_identity_line(line: str) -> dict[str, str] | None:
    """The identity of :func:`identity_line`, or None when ``line`` is not one."""
    parts = line.rstrip("\r\n").split(" ")
    if parts[:2] != ["#", SCHEMA]:
        return None
    fields = dict(p.partition("=")[::2] for p in parts[2:])
    if set(fields) != set(IDENTITY_FIELDS):
        return None
    return fields


class _Writer:
    """Streams a sweep: ``begin`` once, ``rows`` per chunk, ``end`` once."""

    def __init__(self, out: IO[str], columns: Sequence[str]) -> None:
        self.out = out
        self.columns = list(columns)

    def begin(self, meta: Mapping[str, Any]) -> None:
        """Write what precedes the rows."""

    def rows(self, cols: Sequence[Column]) -> None:
        """Write one chunk of rows."""

    def end(self, summary: Mapping[str, Any]) -> None:
        """Write what follows the rows."""


class CsvWriter(_Writer):
    """The identity line (a ``#`` comment), a header line, one line per point (``\\n``
    line ends), then the digest line of :data:`DIGEST_PREFIX`.  Text cells pass
    :func:`csv_text`."""

    def begin(self, meta: Mapping[str, Any]) -> None:
        self._digest = Digesting(self.out)
        self.out = self._digest  # type: ignore[assignment]  # a write()-only stream is all csv needs
        if "sweep" in meta:
            self.out.write(identity_line(meta["sweep"]) + "\n")
        self._w = csv.writer(self.out, lineterminator="\n")
        self._w.writerow(self.columns)
        self._plain = True  # no cell can need quoting: join rows directly (as csv.writer would)

    def rows(self, cols: Sequence[Column]) -> None:
        cols = [Column(c.name, c.kind, c.values, tuple(map(csv_text, c.cats))) if c.cats else c for c in cols]
        if self._plain and any(_CSV_SPECIAL.search(t) for c in cols for t in c.cats):
            self._plain = False
        self._rows(cols)

    def text_row(self, row: Sequence[str]) -> None:
        """Write one row given as cell texts (merge)."""
        self._w.writerow([csv_text(c) for c in row])

    def end(self, summary: Mapping[str, Any]) -> None:
        self._digest.out.write(DIGEST_PREFIX + digest_text(self._digest.hash) + "\n")

    def _rows(self, cols: Sequence[Column]) -> None:
        N = len(cols[0].values)
        for s in range(0, N, _WRITE_SLICE):
            part = [_csv_cells(_slice(c, s)) for c in cols]
            if self._plain:
                self.out.write("".join(f"{line}\n" for line in map(",".join, zip(*part, strict=True))))
            else:
                self._w.writerows(zip(*part, strict=True))


class JsonWriter(_Writer):
    """One JSON object: metadata, ``rows`` (one object per line), ``summary``."""

    def begin(self, meta: Mapping[str, Any]) -> None:
        self._digest = JsonDigest()
        self.out.write("{\n")
        for k, v in meta.items():
            self.out.write(f"  {self._digest.meta(k, v)},\n")
        self.out.write('  "rows": [')
        self._first = True

    def rows(self, cols: Sequence[Column]) -> None:
        N = len(cols[0].values)
        for s in range(0, N, _WRITE_SLICE):
            part = [_json_cells(_slice(c, s)) for c in cols]
            self.dict_rows(dict(zip(self.columns, r, strict=True)) for r in zip(*part, strict=True))

    def dict_rows(self, rows: Iterable[Mapping[str, Any]]) -> None:
        """Rows given as dicts (merge)."""
        buf = []
        for r in rows:
            buf.append(("\n    " if self._first else ",\n    ") + self._digest.row(r))
            self._first = False
        self.out.write("".join(buf))

    def end(self, summary: Mapping[str, Any]) -> None:
        self.out.write("\n  ],\n" if not self._first else "],\n")
        self.out.write(f'  "digest": "{self._digest.text()}",\n')
        self.out.write(f'  "summary": {json.dumps(summary)}\n}}\n')


class MdWriter(_Writer):
    """A markdown table for people (6 significant digits), then the summary."""

    def begin(self, meta: Mapping[str, Any]) -> None:
        from ..base.fmt import md_code, md_inline

        self.out.write(f"# Sweep of {md_inline(meta['system'])} ({md_code(meta['file'])})\n\n")
        self.out.write(f"{meta['points']} points: {md_inline(meta['description'])}\n\n")
        if meta.get("fixed"):
            fixed = ", ".join(f"{k} = {v}" for k, v in meta["fixed"].items())
            self.out.write(f"Fixed: {fixed}\n\n")
        per = [c["id"] for c in meta["checks"] if c["kind"] == "per-point"]
        spot = list(dict.fromkeys(c["id"] for c in meta["checks"] if c["kind"] == "spot"))
        self.out.write(f"Model checks per point: {', '.join(per) or 'none (decided once)'}")
        if spot:
            self.out.write(f"; at spot points only: {', '.join(spot)}")
        self.out.write(f".  Linearization: {'on' if meta['linearize'] else 'off'}.")
        if meta.get("corrected"):
            which = "the file's C" if meta.get("correction") == "given" else "the minimum-norm C per point"
            self.out.write(f"  Corrected law u_C = u - C (q - q_d), {which}.")
        self.out.write("\n\n")
        self.out.write("| " + " | ".join(self.columns) + " |\n")
        self.out.write("|" + "|".join("---:" if c not in STR_COLUMNS else "---" for c in self.columns) + "|\n")

    def rows(self, cols: Sequence[Column]) -> None:
        N = len(cols[0].values)
        for s in range(0, N, _WRITE_SLICE):
            part = [_md_cells(_slice(c, s)) for c in cols]
            cells = (" | ".join(x.replace("|", "\\|") for x in r) for r in zip(*part, strict=True))
            self.out.write("".join(f"| {r} |\n" for r in cells))

    def end(self, summary: Mapping[str, Any]) -> None:
        self.out.write("\n" + summary_line(summary) + "\n")


WRITERS: dict[Format, type[_Writer]] = {Format.CSV: CsvWriter, Format.JSON: JsonWriter, Format.MD: MdWriter}


# ---------------------------------------------------------------------------
# Summaries and --require
# ---------------------------------------------------------------------------


class Summary:
    """Counts over the rows written (the same from columns and from merged rows)."""

    def __init__(self) -> None:
        self.points = 0
        self.verdicts = dict.fromkeys(VERDICTS, 0)
        self.feasible = 0
        self.model_failed = 0
        self.cases: dict[str, int] = {}

    def add(self, verdict: str | None, feasible: bool | None, failed: str | None, case: str | None) -> None:
        """Count one row."""
        self.points += 1
        if verdict is not None:
            self.verdicts[verdict] += 1
        if feasible:
            self.feasible += 1
        if failed:
            self.model_failed += 1
        if case:
            self.cases[case] = self.cases.get(case, 0) + 1

    def add_columns(self, cols: Sequence[Column]) -> None:
        """Count a chunk."""
        by = {c.name: c for c in cols}
        vt = np.asarray(by["verdict"].values, dtype=np.int64)
        self.points += len(vt)
        counts = np.bincount(vt[vt >= 0], minlength=len(VERDICTS))
        for k, v in enumerate(VERDICTS):
            self.verdicts[v] += int(counts[k])
        self.feasible += int(np.sum(by["feasible"].values == 1))
        self.model_failed += int(np.sum(by["failed_check"].values >= 0))
        if "case" in by and by["case"].cats:
            cv = np.asarray(by["case"].values, dtype=np.int64)
            counts = np.bincount(cv[cv >= 0], minlength=len(by["case"].cats))
            for k, name in enumerate(by["case"].cats):
                if counts[k]:
                    self.cases[name] = self.cases.get(name, 0) + int(counts[k])

    def as_dict(self) -> dict[str, Any]:
        """JSON form (keys in a fixed order)."""
        return {
            "points": self.points,
            "verdicts": dict(self.verdicts),
            "feasible": self.feasible,
            "model_failed": self.model_failed,
            "cases": {k: self.cases[k] for k in sorted(self.cases)},
        }


def summary_line(summary: Mapping[str, Any]) -> str:
    """``1000 points: 10 pass, 980 fail, 10 inconclusive; 990 feasible; ...``."""
    v = summary["verdicts"]
    text = (
        f"{summary['points']} points: {v['pass']} pass, {v['fail']} fail, {v['inconclusive']} inconclusive;"
        f" {summary['feasible']} feasible; {summary['model_failed']} failed a model check"
    )
    if summary.get("cases"):
        text += "; cases " + ", ".join(f"{k} {n}" for k, n in summary["cases"].items())
    return text


@dataclass(frozen=True)
class Failure:
    """A point that falls short of ``--require``."""

    index: int
    values: tuple[tuple[str, float], ...]
    verdict: str
    reason: str
    feasible: bool | None

    def describe(self) -> str:
        """``point 12 (k = 100, a1 = 2): fail (infeasible)``."""
        vals = ", ".join(f"{k} = {v:.6g}" for k, v in self.values)
        feas = {True: "feasible", False: "not feasible", None: "feasibility undecided"}[self.feasible]
        return f"point {self.index} ({vals}): {self.verdict} ({self.reason}; {feas})"


def shortfalls(cols: Sequence[Column], require: Require) -> np.ndarray:
    by = {c.name: c for c in cols}
    if require is Require.FEASIBLE:
        return np.asarray(by["feasible"].values != 1)
    return np.asarray(by["verdict"].values != VERDICTS.index("pass"))


class Failures:
    def __init__(self) -> None:
        self.count = 0
        self.shown: list[Failure] = []


# ---------------------------------------------------------------------------
# Text files rewritten in place (table --update, invariants -o)
# ---------------------------------------------------------------------------


def read_text_as_is(path: Path, *, option: str) -> str:
    """The text of a file that is rewritten in part, its line endings (CRLF, CR) kept.

    The one reader of ``table --update`` and ``invariants -o``: read without newline
    translation, so that writing it back through :func:`atomic_output` (which does not
    translate either) leaves every byte outside the replaced part as it was.

    Raises
    ------
    UsageError
        When the file cannot be read or is not UTF-8 text (``{option} PATH: ...``).
    """
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            return fh.read()
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise UsageError(f"{option} {path}: not UTF-8 text (byte {exc.start})") from None


def line_ending(text: str) -> str:
    """The line ending of ``text``: that of its first line (``\\r\\n``, ``\\r`` or ``\\n``)."""
    m = re.search(r"\r\n|\r|\n", text)
    return m.group() if m else "\n"


# ---------------------------------------------------------------------------
# Atomic output
# ---------------------------------------------------------------------------


@contextmanager
def atomic_output(path: Path | None, stdout: IO[str] | None = None, *, option: str = "-o") -> Iterator[IO[str]]:
    """A text stream that becomes ``path`` only when the body completes.

    The text goes to a temporary file in the target's directory, renamed over
    it with :func:`os.replace` at the end; on any exception (also
    KeyboardInterrupt) the temporary file is removed and the target is left as
    it was.  A symbolic link is followed, so the file it points at is replaced
    and the link stays; an existing file keeps its permission bits, a new one
    gets those the umask allows.  A target that exists and is not a regular
    file (``/dev/stdout``, a FIFO) is written into directly, since renaming
    over it would replace the device node.  This is the one place that writes
    output files (``-o``, ``--junit``, ``invariants -o``).

    Parameters
    ----------
    path
        The target, or None for ``stdout``.
    stdout
        The stream used when ``path`` is None (default :data:`sys.stdout`).
    option
        The option that named ``path``, for the error messages.

    Yields
    ------
    IO[str]
        The stream to write the complete text to.

    Raises
    ------
    UsageError
        When the target cannot be written (``{option} PATH: ...``).
    """
    if path is None:
        import sys

        yield stdout if stdout is not None else sys.stdout
        return
    try:
        st: os.stat_result | None = os.stat(path)  # follows links, also /dev/stdout -> pipe:[...]
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise UsageError(f"{option} {path}: {exc.strerror}") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        try:
            direct = open(path, "w", encoding="utf-8")  # noqa: SIM115 - closed below
        except OSError as exc:
            raise UsageError(f"{option} {path}: cannot write: {exc.strerror}") from None
        with direct:
            yield direct
        return
    target = Path(os.path.realpath(path))
    directory = target.parent
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write in {directory}: {exc.strerror}") from None
    ok = False
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        if st is not None:
            os.chmod(tmp, stat.S_IMODE(st.st_mode))
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
        try:
            os.replace(tmp, target)
        except OSError as exc:
            raise UsageError(f"{option} {path}: cannot replace it: {exc.strerror}") from None
        ok = True
    finally:
        if not ok:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass


