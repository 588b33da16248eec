"""``idapbc merge``: joining the shard outputs of one sweep into the output of a single run.

This module owns the merge: csv shards are streamed and joined k-way in point
index order, json shards are loaded; headers or metadata must agree, and a
point given twice or missing is an error.  Each shard carries its sweep's identity
(:func:`~idapbc_cli.sweeps.writers.sweep_identity`: the system file's sha256, the point
source, ``I/N``, the total and its own number of rows), so shards of different
sweeps, a missing shard and a truncated shard are refused.  Each shard also
carries the digest of its content (CSV: the last line, the sha256 of every byte
before it; JSON: ``digest``, of its metadata and rows), so a shard edited after
the sweep wrote it is refused too, and each shard's indices must be those of
its ``I/N``.  The digest detects edits; it is not a signature (whoever edits
a file can recompute it).
"""

from __future__ import annotations

import csv
import hashlib
import heapq
import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ..base.deadline import step
from ..base.errors import UsageError, display_path
from .writers import (
    DIGEST_PREFIX,
    IDENTITY_FIELDS,
    SCHEMA,
    SHOWN_FAILURES,
    VERDICTS,
    CsvWriter,
    Format,
    JsonDigest,
    JsonWriter,
    Require,
    Summary,
    atomic_output,
    digest_text,
    is_digest,
    parse_identity_line,
)

#: Columns every sweep output has (what merge reads of a row).
_NEEDED = ("index", "verdict", "reason", "feasible")

# ---------------------------------------------------------------------------
# Merge
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MergeOutcome:
    """What ``merge`` joined."""

    files: int
    rows: int
    fmt: Format
    summary: dict[str, Any] | None
    failures: tuple[str, ...]
    failure_count: int

    @property
    def exit_code(self) -> int:
        """1 when ``--require`` is not met, else 0."""
        return 1 if self.failure_count else 0


def _detect(path: Path) -> Format:
    try:
        with path.open(encoding="utf-8") as fh:
            head = fh.read(64).lstrip()
    except OSError as exc:
        raise UsageError(f"merge: cannot read {display_path(path)}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise UsageError(f"merge: {display_path(path)} is not a text file") from None
    if head.startswith("{"):
        return Format.JSON
    if head.startswith(f"# {SCHEMA} "):
        return Format.CSV
    if head.startswith("#") or head.startswith("|"):
        raise UsageError(f"merge: {display_path(path)} is markdown; merge joins csv or json sweep outputs")
    return Format.CSV


def merge(
    paths: Sequence[Path],
    output: Path | None = None,
    *,
    require: Require | None = None,
    stdout: IO[str] | None = None,
) -> MergeOutcome:
    """Join shard outputs of one sweep into the output of a single run.

    Rows are put back in index order (csv: streamed, k-way; json: loaded).  The
    headers (csv) or metadata (json) must agree; a point index given twice or
    missing from the range is an error, as is a mix of formats.

    Raises
    ------
    UsageError
        For inputs that are not shards of one sweep.
    """
    step("merge")
    if not paths:
        raise UsageError("merge: give the shard outputs to join")
    fmts = {_detect(p) for p in paths}
    if len(fmts) > 1:
        raise UsageError("merge: the files mix csv and json")
    fmt = fmts.pop()
    if fmt is Format.JSON:
        return _merge_json(paths, output, require, stdout)
    return _merge_csv(paths, output, require, stdout)


def _check_identities(paths: Sequence[Path], ids: Sequence[Mapping[str, str]]) -> dict[str, str]:
    """Check that the shards are one whole sweep; return the identity of the merged output."""
    first = ids[0]
    for p, d in zip(paths[1:], ids[1:], strict=True):
        for key, what in (("system", "system file"), ("source", "grid, point file or options"), ("total", "total")):
            if d[key] != first[key]:
                raise UsageError(
                    f"merge: {display_path(p)} is a shard of another sweep than {display_path(paths[0])} (another {what})"
                )
    shards: dict[int, Path] = {}
    count = None
    for p, d in zip(paths, ids, strict=True):
        i, n = _shard_of(p, d)
        if count is not None and n != count:
            raise UsageError(f"merge: {display_path(p)} is shard {i}/{n}, but {display_path(paths[0])} is of {count} shards")
        count = n
        if i in shards:
            raise UsageError(f"merge: {display_path(p)} and {display_path(shards[i])} are both shard {i}/{n}")
        shards[i] = p
    assert count is not None
    missing = [f"{i}/{count}" for i in range(count) if i not in shards]
    if missing:
        raise UsageError(f"merge: the sweep has {count} shards; missing: {', '.join(missing)}")
    return {**first, "shard": "0/1", "rows": first["total"]}


def _shard_of(path: Path, identity: Mapping[str, Any]) -> tuple[int, int]:
    """``(I, N)`` of a shard's identity, refusing malformed fields."""
    try:
        if not all(isinstance(identity[k], str) for k in IDENTITY_FIELDS):
            raise ValueError
        i, n = (int(x) for x in identity["shard"].split("/"))
        total, rows = int(identity["total"]), int(identity["rows"])
    except ValueError:
        raise UsageError(f"merge: {display_path(path)}: the sweep identity is malformed") from None
    if not (0 <= i < n and total >= 0 and rows >= 0):
        raise UsageError(f"merge: {display_path(path)}: the sweep identity is malformed (shard {identity['shard']})")
    return i, n


def _check_index(path: Path, where: str, ix: int, identity: Mapping[str, str]) -> None:
    """A row's index must lie in the sweep and belong to the shard (``index % N == I``)."""
    i, n = _shard_of(path, identity)
    if not 0 <= ix < int(identity["total"]):
        raise UsageError(f"merge: {where}: point {ix} is not in the sweep of {identity['total']} points")
    if ix % n != i:
        raise UsageError(f"merge: {where}: point {ix} is not in shard {i}/{n} (its index % {n} is {ix % n})")


def _check_digest(path: Path, given: object, computed: str) -> None:
    if given is None:
        raise UsageError(f"merge: {display_path(path)} has no digest (an older idapbc wrote it: run its shard again)")
    if not is_digest(given):
        raise UsageError(f"merge: {display_path(path)} is truncated or malformed: its digest {str(given)[:80]!r} is not sha256:HEX")
    if given != computed:
        raise UsageError(f"merge: {display_path(path)} was edited after the sweep wrote it: its content does not match its digest")


def _check_columns(path: Path, header: Sequence[object]) -> None:
    missing = [c for c in _NEEDED if c not in header]
    if missing or not all(isinstance(c, str) for c in header) or len(set(header)) != len(header):
        raise UsageError(f"merge: {display_path(path)} is not a sweep output (its columns lack {', '.join(missing) or 'distinct names'})")


def _check_rows(path: Path, identity: Mapping[str, str], rows: int) -> None:
    if rows != int(identity["rows"]):
        raise UsageError(
            f"merge: {display_path(path)} is truncated: {rows} of its {identity['rows']} rows"
            f" (shard {identity['shard']})"
        )


def _check_sequence(prev: int, ix: int, where: str) -> None:
    if ix == prev:
        raise UsageError(f"merge: point {ix} appears twice ({where})")
    if ix != prev + 1:
        missing = f"{prev + 1}" if ix == prev + 2 else f"{prev + 1}..{ix - 1}"
        raise UsageError(f"merge: points {missing} are missing (is a shard missing?)")


def _merge_csv(paths: Sequence[Path], output: Path | None, require: Require | None, stdout: IO[str] | None) -> MergeOutcome:
    handles = []
    try:
        readers = []
        header: list[str] | None = None
        ids: list[dict[str, str]] = []
        for p in paths:
            fh = p.open(newline="", encoding="utf-8")
            handles.append(fh)
            first = fh.readline()
            ident = parse_identity_line(first)
            if ident is None:
                raise UsageError(
                    f"merge: {display_path(p)} does not begin with the '# {SCHEMA} ...' identity line of a sweep shard"
                )
            ids.append(ident)
            _check_csv_digest(p)
            rd = csv.reader(_rows_of(fh))
            h = next(rd, None)
            if h is None or not h or h[0] != "index":
                raise UsageError(f"merge: {display_path(p)} is not a sweep csv (its first column is not 'index')")
            _check_columns(p, h)
            if header is None:
                header = h
            elif h != header:
                raise UsageError(f"merge: {display_path(p)} has other columns than {display_path(paths[0])}")
            readers.append(_keyed(rd, p, ident))
        assert header is not None
        merged = _check_identities(paths, ids)
        col = {nm: k for k, nm in enumerate(header)}
        fails: list[str] = []
        count = 0
        rows = 0
        prev = -1
        with atomic_output(output, stdout) as out:
            w = CsvWriter(out, header)
            w.begin({"sweep": merged})
            for ix, where, row in heapq.merge(*readers, key=lambda t: t[0]):
                _check_sequence(prev, ix, where)
                prev = ix
                w.text_row(row)
                rows += 1
                if require is not None and _row_short(row, col, require):
                    count += 1
                    if len(fails) < SHOWN_FAILURES:
                        fails.append(_row_text(row, header, col))
            if rows != int(merged["total"]):
                raise UsageError(f"merge: {rows} rows joined, but the sweep has {merged['total']} points")
            w.end({})
        return MergeOutcome(len(paths), rows, Format.CSV, None, tuple(fails), count)
    except csv.Error as exc:
        raise UsageError(f"merge: not a CSV file ({exc})") from None
    except OSError as exc:
        raise UsageError(f"merge: cannot read {display_path(exc.filename)}: {exc.strerror}") from None
    finally:
        for fh in handles:
            fh.close()


def _check_csv_digest(path: Path) -> None:
    """Refuse a CSV shard whose last line is not the digest of every byte before it.

    Read once, in binary, before anything is merged or written: an edited shard
    leaves no partial output on stdout.
    """
    prefix = DIGEST_PREFIX.encode()
    h = hashlib.sha256()
    digest: bytes | None = None
    try:
        with path.open("rb") as fh:
            for line in fh:
                if digest is not None:
                    raise UsageError(f"merge: {display_path(path)}: text after its digest line (the last line of a shard)")
                if line.startswith(prefix):
                    digest = line[len(prefix):]
                    continue
                h.update(line)
    except OSError as exc:
        raise UsageError(f"merge: cannot read {display_path(path)}: {exc.strerror}") from None
    if digest is None:
        raise UsageError(f"merge: {display_path(path)} is truncated: it ends before its digest line (or an older idapbc wrote it)")
    if not digest.endswith(b"\n"):
        raise UsageError(f"merge: {display_path(path)} is truncated: its digest line is incomplete")
    _check_digest(path, digest[:-1].decode("ascii", "replace"), digest_text(h))


def _rows_of(fh: IO[str]) -> Iterator[str]:
    """The lines of a CSV shard without its digest line (checked already)."""
    for line in fh:
        if not line.startswith(DIGEST_PREFIX):
            yield line


def _keyed(rd: Any, path: Path, identity: Mapping[str, str]) -> Iterator[tuple[int, str, list[str]]]:
    prev = -1
    width: int | None = None
    rows = 0
    for row in rd:
        line = rd.line_num + 1  # the line in the file: the identity line came first
        if width is None:
            width = len(row)
        if len(row) != width:
            raise UsageError(f"merge: {display_path(path)}:{line}: the row has {len(row)} cells, not {width} (is the file truncated?)")
        rows += 1
        try:
            ix = int(row[0])
        except (ValueError, IndexError):
            raise UsageError(f"merge: {display_path(path)}:{line}: the index {row[:1]} is not an integer") from None
        if ix <= prev:
            raise UsageError(f"merge: {display_path(path)}:{line}: rows are not in index order")
        _check_index(path, f"{display_path(path)}:{line}", ix, identity)
        prev = ix
        yield ix, f"{display_path(path)}:{line}", row
    _check_rows(path, identity, rows)


def _row_short(row: Sequence[str], col: Mapping[str, int], require: Require) -> bool:
    if require is Require.FEASIBLE:
        return row[col["feasible"]] != "true"
    return row[col["verdict"]] != "pass"


def _row_text(row: Sequence[str], header: Sequence[str], col: Mapping[str, int]) -> str:
    end = col["verdict"]
    vals = ", ".join(f"{h} = {v}" for h, v in zip(header[1:end], row[1:end], strict=True))
    return f"point {row[0]} ({vals}): {row[col['verdict']]} ({row[col['reason']]})"


def _check_json_shard(path: Path, doc: Mapping[str, Any]) -> None:
    """The rows of a JSON shard: objects with the shard's columns, integer indices of its
    ``I/N`` in increasing order, known verdicts; then its digest."""
    header = doc.get("columns")
    if not isinstance(header, list):
        raise UsageError(f"merge: {display_path(path)} is not a sweep output (no 'columns' list)")
    _check_columns(path, header)
    ident = doc["sweep"]
    digest = JsonDigest()
    try:
        for k, v in doc.items():
            if k not in ("rows", "summary", "digest"):
                digest.meta(k, v)
    except ValueError:  # NaN or Infinity: never written by a sweep
        raise UsageError(f"merge: {display_path(path)}: a metadata value is not finite") from None
    prev = -1
    for n, r in enumerate(doc["rows"]):
        where = f"{display_path(path)}: rows[{n}]"
        if not isinstance(r, dict) or list(r) != header:
            raise UsageError(f"merge: {where} is not a row object with the keys of 'columns'")
        ix = r["index"]
        if type(ix) is not int:  # not bool, not 1.5
            raise UsageError(f"merge: {where}: the index {json.dumps(ix)[:40]} is not an integer")
        if ix <= prev:
            raise UsageError(f"merge: {where}: rows are not in index order")
        _check_index(path, where, ix, ident)
        prev = ix
        if r["verdict"] not in (*VERDICTS, None) or r["feasible"] not in (True, False, None):
            raise UsageError(f"merge: {where}: the verdict or feasible value is not one a sweep writes")
        for key in ("failed_check", "case", "reason"):
            if key in r and r[key] is not None and not isinstance(r[key], str):
                raise UsageError(f"merge: {where}: {key} is not text")
        odd = next((k for k, v in r.items() if v is not None and not isinstance(v, bool | int | float | str)), None)
        if odd is not None:
            raise UsageError(f"merge: {where}: {odd} is not a number, text, true, false or null")
        try:
            digest.row(r)
        except ValueError:  # NaN or Infinity: never written by a sweep
            raise UsageError(f"merge: {where}: a value is not finite") from None
    _check_digest(path, doc.get("digest"), digest.text())


def _merge_json(paths: Sequence[Path], output: Path | None, require: Require | None, stdout: IO[str] | None) -> MergeOutcome:
    docs = []
    for p in paths:
        try:
            with p.open(encoding="utf-8") as fh:
                d = json.load(fh)
        except (OSError, json.JSONDecodeError) as exc:
            raise UsageError(f"merge: cannot read {display_path(p)} as JSON ({exc})") from None
        except RecursionError:
            raise UsageError(f"merge: cannot read {display_path(p)} as JSON (nested too deeply)") from None
        if not isinstance(d, dict) or d.get("schema") != SCHEMA or not isinstance(d.get("rows"), list):
            raise UsageError(f"merge: {display_path(p)} is not an {SCHEMA} document")
        ident = d.get("sweep")
        if not isinstance(ident, dict) or set(ident) != set(IDENTITY_FIELDS):
            raise UsageError(f"merge: {display_path(p)} has no sweep identity ('sweep' key) of a sweep shard")
        _shard_of(p, ident)
        _check_rows(p, ident, len(d["rows"]))
        _check_json_shard(p, d)
        docs.append(d)
    merged = _check_identities(paths, [d["sweep"] for d in docs])
    meta = {k: v for k, v in docs[0].items() if k not in ("rows", "summary", "sweep", "digest")}
    for p, d in zip(paths[1:], docs[1:], strict=True):
        if {k: v for k, v in d.items() if k not in ("rows", "summary", "sweep", "digest")} != meta:
            raise UsageError(f"merge: {display_path(p)} is a shard of another sweep than {display_path(paths[0])}")
    meta["sweep"] = merged
    rows = sorted((r for d in docs for r in d["rows"]), key=lambda r: r["index"])
    prev = -1
    summary = Summary()
    fails: list[str] = []
    count = 0
    header = meta.get("columns", [])
    col = {nm: k for k, nm in enumerate(header)}
    for r in rows:
        _check_sequence(prev, int(r["index"]), "json rows")
        prev = int(r["index"])
        summary.add(r.get("verdict"), r.get("feasible"), r.get("failed_check"), r.get("case"))
        if require is not None:
            short = r.get("feasible") is not True if require is Require.FEASIBLE else r.get("verdict") != "pass"
            if short:
                count += 1
                if len(fails) < SHOWN_FAILURES:
                    cells = ["" if r.get(h) is None else str(r.get(h)) for h in header]
                    fails.append(_row_text(cells, header, col))
    if len(rows) != int(merged["total"]):
        raise UsageError(f"merge: {len(rows)} rows joined, but the sweep has {merged['total']} points")
    with atomic_output(output, stdout) as out:
        w = JsonWriter(out, header)
        w.begin(meta)
        w.dict_rows(rows)
        w.end(summary.as_dict())
    return MergeOutcome(len(paths), len(rows), Format.JSON, summary.as_dict(), tuple(fails), count)


