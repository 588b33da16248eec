"""Sweep output as Parquet (``--format parquet``): the writer, the reader and its digest.

This module owns the Parquet form of a sweep output.  Columns keep their types: ``int``
as int64, ``float`` as float64 (missing: null), ``tri`` as bool (missing: null) and
``cat`` as dictionary-encoded strings (missing: null).  One row group is written per
chunk.  The sweep's metadata (that of a JSON output: ``schema``, ``system``, ...,
``columns``, the identity ``sweep``, the ``digest`` and the ``summary``) is one JSON
text under the key :data:`~idapbc_cli.sweeps.writers.PARQUET_KEY` of the file's key-value
metadata, written when the file is closed.

The digest (:class:`ColumnDigest`) covers the values, not the file's bytes, so that
the same rows give the same digest however they are split into row groups or
dictionary pages: per column, the sha256 of its values in a canonical byte form (int64
and float64 little-endian, a missing float as the quiet NaN ``0x7ff8000000000000``;
bool as int8 -1/0/1; text as a 4-byte little-endian length and the UTF-8 bytes, a
missing text as ``ff ff ff ff``); the digest is the sha256 of the lines
``NAME:HEX\\n``, one per column in order.

pyarrow is optional (``pip install 'idapbc[parquet]'``): it is imported only here,
and only when a Parquet file is written or read.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from typing import IO, Any

import numpy as np

from ..base.errors import UsageError
from .writers import PARQUET_KEY, Column, digest_text

#: The missing float in the digest's byte form.
_NAN = np.frombuffer(bytes.fromhex("000000000000f87f"), dtype="<f8")[0]
_MISSING_TEXT = b"\xff\xff\xff\xff"
INSTALL = "pip install 'idapbc[parquet]'"


def arrow(what: str) -> tuple[Any, Any]:
    """``(pyarrow, pyarrow.parquet)``, or a usage error naming the extra to install.

    Parameters
    ----------
    what
        What needs pyarrow (the start of the message), e.g. ``--format parquet``.

    Raises
    ------
    UsageError
        When pyarrow is not installed.
    """
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise UsageError(f"{what} needs pyarrow, which is not installed: {INSTALL}") from None
    return pa, pq


def to_arrays(cols: Sequence[Column]) -> list[Any]:
    """The pyarrow arrays of a chunk's columns (types as in the module docstring)."""
    pa, _ = arrow("--format parquet")
    out = []
    for c in cols:
        v = np.asarray(c.values)
        if c.kind == "int":
            out.append(pa.array(v.astype(np.int64), type=pa.int64()))
        elif c.kind == "float":
            f = v.astype(np.float64)
            out.append(pa.array(f, mask=np.isnan(f), type=pa.float64()))
        elif c.kind == "tri":
            out.append(pa.array(v == 1, mask=v < 0, type=pa.bool_()))
        else:
            codes, cats = _canonical_codes(v, c.cats)
            out.append(pa.DictionaryArray.from_arrays(pa.array(codes, mask=codes < 0), pa.array(cats, pa.string())))
    return out


def _canonical_codes(codes: np.ndarray, cats: Sequence[str]) -> tuple[np.ndarray, list[str]]:
    """Codes into the sorted texts a chunk uses (-1 missing): a chunk's dictionary depends on
    its values alone, so a merged file has the row groups of a single run."""
    codes = np.asarray(codes, dtype=np.int64)
    used = np.unique(codes[codes >= 0])
    texts = [cats[k] for k in used.tolist()]
    order = sorted(range(len(texts)), key=texts.__getitem__)
    remap = np.full(len(cats) + 1, -1, dtype=np.int32)
    for new, old in enumerate(order):
        remap[int(used[old]) + 1] = new
    return remap[codes + 1], [texts[k] for k in order]


def _canonical(arr: Any) -> bytes:
    """One pyarrow array's values in the digest's byte form."""
    pa, _ = arrow("--format parquet")
    import pyarrow.compute as pc

    t = arr.type
    if pa.types.is_int64(t):
        return bytes(np.asarray(arr.to_numpy(zero_copy_only=False), dtype="<i8").tobytes())
    if pa.types.is_float64(t):
        f = np.array(arr.to_numpy(zero_copy_only=False), dtype="<f8")
        f[np.isnan(f)] = _NAN
        return bytes(f.tobytes())
    if pa.types.is_boolean(t):
        b = np.asarray(arr.fill_null(False).to_numpy(zero_copy_only=False), dtype=np.int8).copy()
        b[np.asarray(arr.is_null().to_numpy(zero_copy_only=False), dtype=bool)] = -1
        return bytes(b.tobytes())
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        arr = pc.dictionary_encode(arr)
        t = arr.type
    if pa.types.is_dictionary(t) and pa.types.is_string(t.value_type):
        table = [len(e := s.encode("utf-8")).to_bytes(4, "little") + e for s in arr.dictionary.to_pylist()]
        lookup = np.array([*table, _MISSING_TEXT], dtype=object)
        codes = np.asarray(arr.indices.fill_null(-1).to_numpy(zero_copy_only=False), dtype=np.int64)
        return b"".join(lookup[codes].tolist())
    raise TypeError(t)


class ColumnDigest:
    """The digest of a Parquet output, fed one table (row group) at a time."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = list(names)
        self.hashes = [hashlib.sha256() for _ in self.names]

    def update(self, arrays: Sequence[Any]) -> None:
        """Hash the next rows (one array or chunked array per column, in order).

        Raises
        ------
        TypeError
            For a column of a type no sweep writes.
        """
        for h, arr in zip(self.hashes, arrays, strict=True):
            for chunk in getattr(arr, "chunks", [arr]):
                h.update(_canonical(chunk))

    def text(self) -> str:
        """``sha256:HEX``."""
        top = hashlib.sha256()
        for name, h in zip(self.names, self.hashes, strict=True):
            top.update(f"{name}:{h.hexdigest()}\n".encode())
        return digest_text(top)


class ParquetWriter:
    """A Parquet file: one row group per chunk, the metadata in the key-value metadata.

    Streams as the text writers do (``begin`` once, ``rows`` per chunk, ``end`` once);
    ``out`` is a binary stream.  The metadata is that of
    :class:`~idapbc_cli.sweeps.writers.JsonWriter`, with ``digest`` and ``summary`` added at
    :meth:`end`.
    """

    def __init__(self, out: IO[bytes], columns: Sequence[str]) -> None:
        self.out = out
        self.columns = list(columns)

    def begin(self, meta: Mapping[str, Any]) -> None:
        """Keep the metadata (written at :meth:`end`, with the digest)."""
        self._arrow = arrow("--format parquet")
        self._meta = dict(meta)
        self._digest = ColumnDigest(self.columns)
        self._pq: Any = None

    def rows(self, cols: Sequence[Column]) -> None:
        """Write one chunk as a row group (an empty chunk fixes the schema only)."""
        pa, pq = self._arrow
        arrays = to_arrays(cols)
        table = pa.Table.from_arrays(arrays, names=[c.name for c in cols])
        self._digest.update(arrays)
        if self._pq is None:
            self._pq = pq.ParquetWriter(self.out, table.schema, compression="zstd")
        self._pq.write_table(table, row_group_size=max(len(table), 1))

    def end(self, summary: Mapping[str, Any]) -> None:
        """Write the metadata and close the file."""
        if self._pq is None:
            raise UsageError("--format parquet: no rows and no columns to write")  # never: run_sweep writes 0 rows
        self._meta["digest"] = self._digest.text()
        self._meta["summary"] = dict(summary)
        self._pq.add_key_value_metadata({PARQUET_KEY: json.dumps(self._meta, allow_nan=False)})
        self._pq.close()


def read_meta(path: Any) -> dict[str, Any] | None:
    """The sweep metadata of a Parquet file (None when it has none)."""
    _, pq = arrow("merge")
    kv = pq.read_metadata(path).metadata or {}
    raw = kv.get(PARQUET_KEY.encode())
    if raw is None:
        return None
    doc = json.loads(raw.decode("utf-8"))
    return doc if isinstance(doc, dict) else None


def columns_of(table: Any) -> list[Column]:
    """A table's columns as :class:`Column` objects (text columns re-encoded once).

    Raises
    ------
    TypeError
        For a column of a type no sweep writes.
    """
    pa, _ = arrow("merge")
    import pyarrow.compute as pc

    out = []
    for name, col in zip(table.column_names, table.columns, strict=True):
        t = col.type
        if pa.types.is_int64(t):
            out.append(Column(name, "int", np.asarray(col.to_numpy(), dtype=np.int64)))
        elif pa.types.is_float64(t):
            out.append(Column(name, "float", np.asarray(col.to_numpy(), dtype=np.float64)))
        elif pa.types.is_boolean(t):
            b = np.asarray(col.fill_null(False).to_numpy(), dtype=np.int8).copy()
            b[np.asarray(col.is_null().to_numpy(), dtype=bool)] = -1
            out.append(Column(name, "tri", b))
        elif (pa.types.is_dictionary(t) and pa.types.is_string(t.value_type)) or pa.types.is_string(t):
            enc = pc.dictionary_encode(col.cast(pa.string()).combine_chunks())
            codes = np.asarray(enc.indices.fill_null(-1).to_numpy(zero_copy_only=False), dtype=np.int64)
            out.append(Column(name, "cat", codes, tuple(enc.dictionary.to_pylist())))
        else:
            raise TypeError(t)
    return out
