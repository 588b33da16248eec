"""``idapbc merge``: joining the shard outputs of one sweep into the output of a single run.

This module owns the merge: csv shards are streamed and joined k-way in point
index order, json and parquet shards are loaded; headers or metadata must agree, and a
point given twice or missing is an error.  Each shard carries its sweep's identity
(:func:`~idapbc_cli.sweeps.writers.sweep_identity`: the system file's sha256, the point
source, ``I/N``, the total and its own number of rows), so shards of different
sweeps, a missing shard and a truncated shard are refused.  Each shard also
carries the digest of its content, so a shard edited after the sweep wrote it is
refused too, and each shard's indices must be those of its ``I/N``.  Where they are:

* CSV: the sidecar ``OUT.meta.json`` beside the shard (:func:`~idapbc_cli.sweeps.writers.sidecar_path`)
  holds the identity and the sha256 and size of the CSV file's bytes.  A shard without
  its sidecar is refused, unless ``allow_missing_meta``: then nothing of the identity
  is checked (only the header, the index order, duplicates and gaps), and the output
  gets no sidecar.
* JSON: the keys ``sweep`` and ``digest`` (of its metadata and rows), inline.
* Parquet: the file's key-value metadata (:mod:`idapbc_cli.sweeps.parquet`).

The digest detects edits; it is not a signature (whoever edits a file can recompute it).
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

import numpy as np

from ..base.deadline import step
from ..base.errors import UsageError, display_path
from .writers import (
    IDENTITY_FIELDS,
    META_SCHEMA,
    PARQUET_KEY,
    SCHEMA,
    SHOWN_FAILURES,
    VERDICTS,
    Column,
    CsvWriter,
    Format,
    JsonDigest,
    JsonWriter,
    Require,
    Summary,
    atomic_output,
    digest_text,
    is_digest,
    remove_stale,
    sidecar_doc,
    sidecar_path,
    sidecar_target,
    write_sidecar,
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
    unchecked: tuple[str, ...] = ()


def _detect(path: Path) -> Format:
    try:
        with path.open("rb") as fh:
            raw = fh.read(64)
    except OSError as exc:
        raise UsageError(f"merge: cannot read {display_path(path)}: {exc.strerror}") from None
    if raw.startswith(b"PAR1"):
        return Format.PARQUET
    try:
        head = raw.decode("utf-8", "strict").lstrip()
    except UnicodeDecodeError as exc:
        if exc.start < len(raw) - 3:  # not a character cut at the 64th byte
            raise UsageError(f"merge: {display_path(path)} is not a text file") from None
        head = raw[: exc.start].decode("utf-8").lstrip()
    if head.startswith("{"):
        if path.name.endswith(".meta.json") and _is_sidecar(path):
            raise UsageError(
                f"merge: {display_path(path)} is the sidecar of a CSV shard; give the CSV (merge reads its sidecar beside it)"
            )
        return Format.JSON
    if head.startswith(f"# {SCHEMA} "):
        raise UsageError(
            f"merge: {display_path(path)} begins with a '# {SCHEMA}' comment line: an older idapbc wrote it; run its shard again"
        )
    if head.startswith("#") or head.startswith("|"):
        raise UsageError(f"merge: {display_path(path)} is markdown; merge joins csv, json or parquet sweep outputs")
    return Format.CSV


def _is_sidecar(path: Path) -> bool:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return False
    return isinstance(doc, dict) and doc.get("schema") == META_SCHEMA


def merge(
    paths: Sequence[Path],
    output: Path | None = None,
    *,
    require: Require | None = None,
    stdout: IO[str] | None = None,
    allow_missing_meta: bool = False,
) -> MergeOutcome:
    """Join shard outputs of one sweep into the output of a single run.

    Rows are put back in index order (csv: streamed, k-way; json, parquet: loaded).  The
    headers (csv) or metadata (json, parquet) must agree; a point index given twice or
    missing from the range is an error, as is a mix of formats.  The output has the
    format of the inputs.

    Parameters
    ----------
    paths
        The shard outputs.
    output
        Where the merged output goes (None: ``stdout``; Parquet needs a file).
    require
        Count (and show the first of) the points that fall short of it.
    stdout
        The stream used without ``output``.
    allow_missing_meta
        Join CSV shards that lack their sidecar ``OUT.meta.json``, without checking
        their identity, row counts or digests (see the module docstring).

    Returns
    -------
    MergeOutcome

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
        raise UsageError(f"merge: the files mix {' and '.join(sorted(f.value for f in fmts))}")
    fmt = fmts.pop()
    if fmt is Format.JSON:
        return _merge_json(paths, output, require, stdout)
    if fmt is Format.PARQUET:
        return _merge_parquet(paths, output, require)
    return _merge_csv(paths, output, require, stdout, allow_missing_meta)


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


def _read_sidecar(path: Path, allow_missing: bool) -> dict[str, Any] | None:
    """The sidecar of the CSV shard ``path`` (None when it has none and that is allowed)."""
    side = sidecar_path(path)
    try:
        text = side.read_text(encoding="utf-8")
    except FileNotFoundError:
        if allow_missing:
            return None
        raise UsageError(
            f"merge: {display_path(path)} has no sidecar {display_path(side)} (the identity of its sweep, which"
            " sweep -o writes beside the CSV); give --allow-missing-meta to join CSV files without one, unchecked"
        ) from None
    except OSError as exc:
        raise UsageError(f"merge: cannot read {display_path(side)}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise UsageError(f"merge: {display_path(side)} is not a text file") from None
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise UsageError(f"merge: {display_path(side)} is not the sidecar of a sweep CSV ({exc})") from None
    if not isinstance(doc, dict) or doc.get("schema") != META_SCHEMA:
        raise UsageError(f"merge: {display_path(side)} is not the sidecar of a sweep CSV (no schema {META_SCHEMA})")
    ident = doc.get("sweep")
    if not isinstance(ident, dict) or set(ident) != set(IDENTITY_FIELDS):
        raise UsageError(f"merge: {display_path(side)} has no sweep identity ('sweep' key) of a sweep shard")
    _shard_of(path, ident)
    return doc


def _check_file(path: Path, side: Mapping[str, Any]) -> None:
    """Refuse a CSV shard whose bytes are not those its sidecar records (sha256 and size).

    Read once, in binary, before anything is merged or written: an edited shard
    leaves no partial output on stdout.
    """
    given, size = side.get("digest"), side.get("bytes")
    if not is_digest(given):
        raise UsageError(
            f"merge: {display_path(sidecar_path(path))} is truncated or malformed: its digest {str(given)[:80]!r} is not sha256:HEX"
        )
    if type(size) is not int or size < 0:
        raise UsageError(f"merge: {display_path(sidecar_path(path))} is malformed: its bytes {str(size)[:40]!r} is not a size")
    h = hashlib.sha256()
    got = 0
    try:
        with path.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
                got += len(block)
    except OSError as exc:
        raise UsageError(f"merge: cannot read {display_path(path)}: {exc.strerror}") from None
    if got != size:
        raise UsageError(
            f"merge: {display_path(path)} was edited after the sweep wrote it: {got} bytes, its sidecar says {size}"
            f" ({'truncated or changed' if got < size else 'appended to or changed'})"
        )
    _check_digest(path, given, digest_text(h))


def _merge_csv(
    paths: Sequence[Path], output: Path | None, require: Require | None, stdout: IO[str] | None, allow_missing: bool
) -> MergeOutcome:
    sides = [_read_sidecar(p, allow_missing) for p in paths]
    unchecked = tuple(display_path(p) for p, d in zip(paths, sides, strict=True) if d is None)
    checked = not unchecked
    if checked:
        for p, d in zip(paths, sides, strict=True):
            assert d is not None
            _check_file(p, d)
    handles = []
    try:
        readers = []
        header: list[str] | None = None
        for p, d in zip(paths, sides, strict=True):
            fh = p.open(newline="", encoding="utf-8")
            handles.append(fh)
            rd = csv.reader(fh)
            try:
                h = next(rd, None)
            except UnicodeDecodeError:
                raise UsageError(f"merge: {display_path(p)} is not UTF-8 text") from None
            if h is None or not h or h[0] != "index":
                raise UsageError(f"merge: {display_path(p)} is not a sweep csv (its first column is not 'index')")
            _check_columns(p, h)
            if header is None:
                header = h
            elif h != header:
                raise UsageError(f"merge: {display_path(p)} has other columns than {display_path(paths[0])}")
            readers.append(_keyed(rd, p, d["sweep"] if checked and d is not None else None))
        assert header is not None
        merged = _check_identities(paths, [d["sweep"] for d in sides if d is not None]) if checked else None
        col = {nm: k for k, nm in enumerate(header)}
        fails: list[str] = []
        count = 0
        rows = 0
        prev = -1
        side = sidecar_target(output)
        with atomic_output(output, stdout, before_replace=lambda: remove_stale(side)) as out:
            w = CsvWriter(out, header)
            w.begin({})
            for ix, where, row in heapq.merge(*readers, key=lambda t: t[0]):
                _check_sequence(prev, ix, where)
                prev = ix
                w.text_row(row)
                rows += 1
                if require is not None and _row_short(row, col, require):
                    count += 1
                    if len(fails) < SHOWN_FAILURES:
                        fails.append(_row_text(row, header, col))
            if merged is not None and rows != int(merged["total"]):
                raise UsageError(f"merge: {rows} rows joined, but the sweep has {merged['total']} points")
            w.end({})
        if side is not None and merged is not None:
            first = sides[0]
            assert first is not None
            write_sidecar(side, sidecar_doc(merged, w.digest, w.size, header, first.get("source")))
        return MergeOutcome(len(paths), rows, Format.CSV, None, tuple(fails), count, unchecked)
    except csv.Error as exc:
        raise UsageError(f"merge: not a CSV file ({exc})") from None
    except OSError as exc:
        raise UsageError(f"merge: cannot read {display_path(exc.filename)}: {exc.strerror}") from None
    finally:
        for fh in handles:
            fh.close()


def _keyed(rd: Any, path: Path, identity: Mapping[str, str] | None) -> Iterator[tuple[int, str, list[str]]]:
    prev = -1
    width: int | None = None
    rows = 0
    it = iter(rd)
    while True:
        try:
            row = next(it)
        except StopIteration:
            break
        except UnicodeDecodeError:
            raise UsageError(f"merge: {display_path(path)} is not UTF-8 text") from None  # decoded ahead: no line
        line = rd.line_num  # the line in the file: the header is line 1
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
        if identity is not None:
            _check_index(path, f"{display_path(path)}:{line}", ix, identity)
        elif ix < 0:
            raise UsageError(f"merge: {display_path(path)}:{line}: point {ix} is not in any sweep")
        prev = ix
        yield ix, f"{display_path(path)}:{line}", row
    if identity is not None:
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




#: Rows per row group of a merged Parquet output (a sweep's default chunk).
_PARQUET_GROUP = 65536


def _parquet_shard(path: Path) -> tuple[Any, dict[str, Any]]:
    """A Parquet shard's table and metadata, checked as a JSON shard is: identity, columns,
    row count, digest and each row's index."""
    from .parquet import ColumnDigest, arrow, read_meta

    pa, pq = arrow(f"merge: {display_path(path)} is Parquet; reading it")
    try:
        meta = read_meta(path)
        table = pq.read_table(path)
    except (OSError, ValueError, UnicodeDecodeError, RecursionError, pa.ArrowException) as exc:
        raise UsageError(f"merge: cannot read {display_path(path)} as Parquet ({str(exc)[:200]})") from None
    if meta is None or meta.get("schema") != SCHEMA:
        raise UsageError(f"merge: {display_path(path)} has no {SCHEMA} metadata (key {PARQUET_KEY!r}) of a sweep shard")
    ident = meta.get("sweep")
    if not isinstance(ident, dict) or set(ident) != set(IDENTITY_FIELDS):
        raise UsageError(f"merge: {display_path(path)} has no sweep identity ('sweep' key) of a sweep shard")
    i, n = _shard_of(path, ident)
    header = meta.get("columns")
    if not isinstance(header, list):
        raise UsageError(f"merge: {display_path(path)} is not a sweep output (no 'columns' list)")
    _check_columns(path, header)
    if table.column_names != header:
        raise UsageError(f"merge: {display_path(path)} is not a sweep output (its columns are not those of its metadata)")
    _check_rows(path, ident, table.num_rows)
    digest = ColumnDigest(header)
    try:
        digest.update(table.columns)
    except TypeError as exc:
        raise UsageError(f"merge: {display_path(path)} is not a sweep output (a column of type {exc})") from None
    _check_digest(path, meta.get("digest"), digest.text())
    if not pa.types.is_int64(table.schema.field("index").type) or table.column("index").null_count:
        raise UsageError(f"merge: {display_path(path)}: the index column is not of integers")
    ix = np.asarray(table.column("index").to_numpy(), dtype=np.int64)
    bad = np.flatnonzero(np.diff(ix) <= 0)
    if bad.size:
        raise UsageError(f"merge: {display_path(path)}: rows[{int(bad[0]) + 1}]: rows are not in index order")
    wrong = np.flatnonzero((ix < 0) | (ix >= int(ident["total"])) | (ix % n != i))
    if wrong.size:
        k = int(wrong[0])
        _check_index(path, f"{display_path(path)}: rows[{k}]", int(ix[k]), ident)
    return table, meta


def _cell(col: Column, k: int) -> str:
    v = col.values[k]
    if col.kind == "float":
        return repr(float(v)) if v == v else ""
    if col.kind == "tri":
        return ("", "false", "true")[int(v) + 1]
    if col.kind == "cat":
        return "" if v < 0 else col.cats[int(v)]
    return str(int(v))


def _verdicts(col: Column, paths: Sequence[Path]) -> Column:
    """The verdict column with codes into :data:`VERDICTS` (what :class:`Summary` counts)."""
    odd = [v for v in col.cats if v not in VERDICTS]
    if odd:
        raise UsageError(f"merge: the verdict {odd[0][:40]!r} in {', '.join(map(display_path, paths))} is not one a sweep writes")
    remap = np.array([-1, *(VERDICTS.index(v) for v in col.cats)], dtype=np.int64)
    return Column(col.name, "cat", remap[np.asarray(col.values, dtype=np.int64) + 1], VERDICTS)


def _merge_parquet(paths: Sequence[Path], output: Path | None, require: Require | None) -> MergeOutcome:
    from .parquet import ParquetWriter, arrow, columns_of

    pa, _ = arrow(f"merge: {display_path(paths[0])} is Parquet; reading it")
    if output is None:
        raise UsageError("merge: Parquet shards merge into a binary file: give -o FILE")
    shards = [_parquet_shard(p) for p in paths]
    merged = _check_identities(paths, [m["sweep"] for _, m in shards])
    skip = ("summary", "sweep", "digest")
    meta = {k: v for k, v in shards[0][1].items() if k not in skip}
    schema = shards[0][0].schema.remove_metadata()
    for p, (t, m) in zip(paths[1:], shards[1:], strict=True):
        if {k: v for k, v in m.items() if k not in skip} != meta:
            raise UsageError(f"merge: {display_path(p)} is a shard of another sweep than {display_path(paths[0])}")
        if t.schema.remove_metadata() != schema:
            raise UsageError(f"merge: {display_path(p)} has other columns than {display_path(paths[0])}")
    table = pa.concat_tables([t for t, _ in shards])
    ix = np.asarray(table.column("index").to_numpy(), dtype=np.int64)
    order = np.argsort(ix, kind="stable")
    ix = ix[order]
    odd = np.flatnonzero(ix != np.arange(len(ix)))
    if odd.size:
        k = int(odd[0])
        _check_sequence(int(ix[k - 1]) if k else -1, int(ix[k]), "parquet rows")
    if len(ix) != int(merged["total"]):
        raise UsageError(f"merge: {len(ix)} rows joined, but the sweep has {merged['total']} points")
    cols = [_verdicts(c, paths) if c.name == "verdict" else c for c in columns_of(table.take(pa.array(order)))]
    summary = Summary()
    summary.add_columns(cols)
    by = {c.name: c for c in cols}
    fails: list[str] = []
    count = 0
    if require is not None:
        short = by["feasible"].values != 1 if require is Require.FEASIBLE else by["verdict"].values != VERDICTS.index("pass")
        bad = np.flatnonzero(short)
        count = int(bad.size)
        header = [c.name for c in cols]
        pos = {nm: k for k, nm in enumerate(header)}
        for k in bad[:SHOWN_FAILURES].tolist():
            fails.append(_row_text([_cell(c, k) for c in cols], header, pos))
    meta["sweep"] = merged
    with atomic_output(output, binary=True) as out:
        w = ParquetWriter(out, [c.name for c in cols])
        w.begin(meta)
        for s in range(0, max(len(ix), 1), _PARQUET_GROUP):
            w.rows([Column(c.name, c.kind, c.values[s : s + _PARQUET_GROUP], c.cats) for c in cols])
        w.end(summary.as_dict())
    return MergeOutcome(len(paths), len(ix), Format.PARQUET, summary.as_dict(), tuple(fails), count)
