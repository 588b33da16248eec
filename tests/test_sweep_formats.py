"""Sweep outputs that data tools read with their default options (issue 22 item 4).

* A CSV output is plain RFC 4180: pandas, polars and DuckDB read it with no options, and
  get the rows a second reader (the csv module) and the grid itself give.
* Its identity lives in the sidecar ``OUT.meta.json`` (docs/ci.md): written after the
  CSV, left alone by a failed run, absent for stdout; merge refuses a shard without one
  unless ``--allow-missing-meta`` says otherwise.
* ``--format parquet``: the same rows with their types (categories dictionary-encoded),
  the identity in the file's key-value metadata, merged byte for byte into one run, an
  edited file refused; without pyarrow a located exit 2 names the extra.
* The CSV writer's bytes are those of the plain rule (``repr`` per float, csv.writer),
  rebuilt here without the package's formatting.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
PENDUBOT = ROOT / "systems" / "pendubot.yaml"
GRID = "k=100:20000:5:log"  # points 0..4; the bound is 2444.46 (tests/test_sweep.py): 0, 1, 2 fail
BOUND = 2444.4642857142894
runner = CliRunner()


def _sweep(out: Path | None, *extra: str, grid: str = GRID) -> Any:
    args = ["sweep", str(PENDUBOT), "--grid", grid, "--spot-checks", "1", *extra]
    if out is not None:
        args += ["-o", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    return r


def _side(path: Path) -> Path:
    return path.with_name(path.name + ".meta.json")


def _expected_k() -> np.ndarray:
    return np.geomspace(100.0, 20000.0, 5)  # the log grid, computed here


def test_pandas_polars_and_duckdb_read_the_csv_with_default_options(tmp_path: Path) -> None:
    out = tmp_path / "one.csv"
    _sweep(out)
    with out.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    header = list(rows[0])
    assert header[:3] == ["index", "k", "verdict"]
    pd = pytest.importorskip("pandas")
    pl = pytest.importorskip("polars")
    duckdb = pytest.importorskip("duckdb")
    frames = {
        "pandas": pd.read_csv(out),
        "polars": pl.read_csv(out).to_pandas(),
        "duckdb": duckdb.read_csv(str(out)).df(),
    }
    for name, df in frames.items():
        assert list(df.columns) == header, name
        assert list(df["index"]) == [0, 1, 2, 3, 4], name
        np.testing.assert_allclose(df["k"].to_numpy(dtype=float), _expected_k(), rtol=1e-15, err_msg=name)
        # the verdict of each point from the bound: k below 2444.46 fails (8)
        assert [v == "fail" for v in df["verdict"]] == [k < BOUND for k in _expected_k()], name
        # floats read back are the floats written (repr round-trips)
        assert df["min_eig"].tolist() == [float(r["min_eig"]) for r in rows], name


def test_the_sidecar_holds_the_identity_and_the_sha256_of_the_csv(tmp_path: Path) -> None:
    out = tmp_path / "s.csv"
    _sweep(out, "--shard", "1/2")
    data = out.read_bytes()
    side = json.loads(_side(out).read_text())
    assert side["schema"] == "idapbc.sweep-meta/1"
    assert side["digest"] == "sha256:" + hashlib.sha256(data).hexdigest() and side["bytes"] == len(data)
    assert side["sweep"] == {
        "system": hashlib.sha256(PENDUBOT.read_bytes()).hexdigest(),
        "source": side["sweep"]["source"],
        "shard": "1/2", "total": "5", "rows": "2",  # indices 1, 3
    }  # fmt: skip
    assert side["source"] == {"grid": [{"name": "k", "start": 100.0, "stop": 20000.0, "num": 5, "log": True}]}
    assert side["columns"] == data.decode().splitlines()[0].split(",")


def test_stdout_gets_no_sidecar_and_a_failed_run_leaves_csv_and_sidecar_as_they_were(tmp_path: Path) -> None:
    r = _sweep(None)
    assert r.stdout.startswith("index,k,verdict,")
    assert not list(tmp_path.iterdir())
    out = tmp_path / "s.csv"
    _sweep(out)
    before = (out.read_bytes(), _side(out).read_bytes())
    bad = runner.invoke(app, ["sweep", str(PENDUBOT), "--grid", "k=-5:5:3", "-o", str(out)])  # a gain <= 0
    assert bad.exit_code == 2, bad.output
    assert (out.read_bytes(), _side(out).read_bytes()) == before
    # another sweep into the same file replaces both
    _sweep(out, grid="k=100:20000:3:log")
    side = json.loads(_side(out).read_text())
    assert side["sweep"]["total"] == "3" and side["digest"] == "sha256:" + hashlib.sha256(out.read_bytes()).hexdigest()


def test_merge_refuses_a_csv_without_its_sidecar_unless_told(tmp_path: Path) -> None:
    one = _sweep(None).stdout
    parts = []
    for i in range(2):
        p = tmp_path / f"s{i}.csv"
        p.write_text(_sweep(None, "--shard", f"{i}/2").stdout)  # stdout: no sidecar
        parts.append(p)
    r = runner.invoke(app, ["merge", *map(str, parts)])
    assert r.exit_code == 2
    assert r.stderr == (
        f"merge: {parts[0]} has no sidecar {parts[0]}.meta.json (the identity of its sweep, which sweep -o writes"
        " beside the CSV); give --allow-missing-meta to join CSV files without one, unchecked\n"
    )
    out = tmp_path / "all.csv"
    r = runner.invoke(app, ["merge", "--allow-missing-meta", *map(str, parts), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_text() == one  # the rows of one run
    assert not _side(out).exists()  # nothing vouches for the output's identity
    assert f"merge: not checked: {parts[0]}, {parts[1]} had no sidecar" in r.stderr
    # unchecked, the index sequence still is: a missing middle shard is seen
    parts3 = []
    for i in range(3):
        p = tmp_path / f"t{i}.csv"
        p.write_text(_sweep(None, "--shard", f"{i}/3").stdout)
        parts3.append(p)
    r = runner.invoke(app, ["merge", "--allow-missing-meta", str(parts3[0]), str(parts3[2])])
    assert r.exit_code == 2 and r.stderr == "merge: points 1 are missing (is a shard missing?)\n", r.stderr


def test_merge_names_a_sidecar_given_as_a_shard_and_an_old_identity_line(tmp_path: Path) -> None:
    out = tmp_path / "s.csv"
    _sweep(out)
    r = runner.invoke(app, ["merge", str(out), str(_side(out))])
    assert r.exit_code == 2
    assert r.stderr == f"merge: {_side(out)} is the sidecar of a CSV shard; give the CSV (merge reads its sidecar beside it)\n"
    old = tmp_path / "old.csv"
    old.write_text("# idapbc.sweep/1 system=0 source=0 shard=0/1 total=5 rows=5\n" + out.read_text())
    r = runner.invoke(app, ["merge", str(old)])
    assert r.exit_code == 2
    assert r.stderr.startswith(f"merge: {old} begins with a '# idapbc.sweep/1' comment line: an older idapbc wrote it")


# ---------------------------------------------------------------------------
# Parquet
# ---------------------------------------------------------------------------


def _parquet_shards(tmp: Path, grid: str = GRID, n: int = 2, *extra: str) -> tuple[list[Path], Path]:
    parts = [tmp / f"s{i}.parquet" for i in range(n)]
    for i, p in enumerate(parts):
        _sweep(p, "--format", "parquet", "--shard", f"{i}/{n}", *extra, grid=grid)
    one = tmp / "one.parquet"
    _sweep(one, "--format", "parquet", *extra, grid=grid)
    return parts, one


def test_parquet_has_the_csv_rows_with_types_and_the_identity_in_its_metadata(tmp_path: Path) -> None:
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    pd = pytest.importorskip("pandas")
    grid = ("k=100:20000:6:log", "--grid", "X0=20:60:3", "--linearize")  # X0 = 20 fails Md_pd: missing figures
    _sweep(tmp_path / "one.csv", "--grid", *grid[2:], grid=grid[0])
    _sweep(tmp_path / "one.parquet", "--format", "parquet", "--grid", *grid[2:], grid=grid[0])
    table = pq.read_table(tmp_path / "one.parquet")
    assert pa.types.is_dictionary(table.schema.field("verdict").type)
    assert pa.types.is_int64(table.schema.field("index").type) and pa.types.is_boolean(table.schema.field("feasible").type)
    frame = pd.read_parquet(tmp_path / "one.parquet")
    with (tmp_path / "one.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(frame.columns) == list(rows[0]) and len(frame) == len(rows) == 18
    for name in frame.columns:
        got = frame[name].tolist()
        if pa.types.is_floating(table.schema.field(name).type):
            want = [float(r[name]) if r[name] else None for r in rows]
            assert [None if g != g else g for g in got] == want, name  # exactly the CSV's floats; '' is null
        elif pa.types.is_boolean(table.schema.field(name).type):
            assert [None if g is None else ("true" if g else "false") for g in got] == [r[name] or None for r in rows], name
        elif pa.types.is_integer(table.schema.field(name).type):
            assert got == [int(r[name]) for r in rows], name
        else:
            assert [g if isinstance(g, str) else None for g in got] == [r[name] or None for r in rows], name
    assert sum(r["failed_check"] == "Md_pd" for r in rows) == 6  # X0 = 20: M_d not positive definite
    meta = json.loads(pq.read_metadata(tmp_path / "one.parquet").metadata[b"idapbc.sweep/1"])
    assert meta["sweep"]["shard"] == "0/1" and meta["sweep"]["total"] == "18" and meta["sweep"]["rows"] == "18"
    assert meta["sweep"]["system"] == hashlib.sha256(PENDUBOT.read_bytes()).hexdigest()
    assert meta["summary"]["points"] == 18 and meta["digest"].startswith("sha256:")


def test_parquet_shards_merge_byte_for_byte_and_edits_are_refused(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    pa = pytest.importorskip("pyarrow")
    parts, one = _parquet_shards(tmp_path, "k=100:20000:7:log", 3)
    out = tmp_path / "all.parquet"
    r = runner.invoke(app, ["merge", str(parts[2]), str(parts[0]), str(parts[1]), "-o", str(out), "--require", "pass"])
    assert r.exit_code == 1, r.output
    assert out.read_bytes() == one.read_bytes()
    # below the bound (8) fails; above it, without --linearize and eta not exact, inconclusive
    ks = np.geomspace(100.0, 20000.0, 7)
    shown = [ln for ln in r.stderr.splitlines() if ln.startswith("  point ")]
    assert "--require pass: 7 point(s) fall short" in r.stderr and len(shown) == 7
    assert [("fail (gains-violate)" in ln) for ln in shown] == [k < BOUND for k in ks]
    assert shown[0] == "  point 0 (k = 100.0): fail (gains-violate)"
    assert shown[6] == "  point 6 (k = 20000.0): inconclusive (not-sufficient)"
    # a missing shard, a repeated one
    r = runner.invoke(app, ["merge", str(parts[0]), str(parts[1]), "-o", str(out)])
    assert r.exit_code == 2 and "the sweep has 3 shards; missing: 2/3" in r.stderr
    # a verdict flipped, metadata kept: the digest no longer matches
    table = pq.read_table(parts[0])
    kv = pq.read_metadata(parts[0]).metadata
    verdicts = table.column("verdict").to_pylist()
    assert verdicts[0] == "fail"
    flipped = table.set_column(
        table.column_names.index("verdict"), "verdict", pa.array(["pass", *verdicts[1:]]).dictionary_encode()
    )
    edited = tmp_path / "edited.parquet"
    w = pq.ParquetWriter(edited, flipped.schema)
    w.write_table(flipped)
    w.add_key_value_metadata({b"idapbc.sweep/1": kv[b"idapbc.sweep/1"]})
    w.close()
    r = runner.invoke(app, ["merge", str(edited), str(parts[1]), str(parts[2]), "-o", str(out)])
    assert r.exit_code == 2
    assert r.stderr == f"merge: {edited} was edited after the sweep wrote it: its content does not match its digest\n"
    # parquet and csv do not mix; parquet needs -o
    csv_shard = tmp_path / "c.csv"
    _sweep(csv_shard)
    r = runner.invoke(app, ["merge", str(parts[0]), str(csv_shard)])
    assert r.exit_code == 2 and r.stderr == "merge: the files mix csv and parquet\n"
    r = runner.invoke(app, ["merge", *map(str, parts)])
    assert r.exit_code == 2 and r.stderr == "merge: Parquet shards merge into a binary file: give -o FILE\n"


def test_parquet_needs_a_file_and_pyarrow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("pyarrow")
    r = runner.invoke(app, ["sweep", str(PENDUBOT), "--grid", GRID, "--format", "parquet"])
    assert r.exit_code == 2 and r.stderr == "--format parquet writes a binary file: give -o FILE\n"
    shard = tmp_path / "s.parquet"
    _sweep(shard, "--format", "parquet")
    for name in ("pyarrow", "pyarrow.parquet", "pyarrow.compute"):
        monkeypatch.setitem(sys.modules, name, None)  # import raises ImportError
    r = runner.invoke(app, ["sweep", str(PENDUBOT), "--grid", GRID, "--format", "parquet", "-o", str(tmp_path / "x")])
    assert r.exit_code == 2
    assert r.stderr == "--format parquet needs pyarrow, which is not installed: pip install 'idapbc[parquet]'\n"
    assert not (tmp_path / "x").exists()
    r = runner.invoke(app, ["merge", str(shard), "-o", str(tmp_path / "m")])
    assert r.exit_code == 2
    assert r.stderr == f"merge: {shard} is Parquet; reading it needs pyarrow, which is not installed: pip install 'idapbc[parquet]'\n"


# ---------------------------------------------------------------------------
# The CSV writer's bytes
# ---------------------------------------------------------------------------


def _reference_csv(cols: list[Any]) -> str:
    """The plain rule: ``repr`` of each float ('' for NaN), ``str`` of each int, true/false/'',
    the category's text (a formula start gets "'"), written by csv.writer with \\n line ends."""
    from idapbc_cli.sweeps.writers import csv_text

    def cell(c: Any, k: int) -> str:
        v = c.values[k]
        if c.kind == "int":
            return str(int(v))
        if c.kind == "float":
            return repr(float(v)) if v == v else ""
        if c.kind == "tri":
            return ("", "false", "true")[int(v) + 1]
        return "" if v < 0 else csv_text(c.cats[int(v)])

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([c.name for c in cols])
    for k in range(len(cols[0].values)):
        w.writerow([cell(c, k) for c in cols])
    return buf.getvalue()


def _written(cols: list[Any]) -> str:
    from idapbc_cli.sweeps.writers import CsvWriter

    buf = io.StringIO()
    w = CsvWriter(buf, [c.name for c in cols])
    w.begin({})
    w.rows(cols)
    w.end({})
    assert w.digest == "sha256:" + hashlib.sha256(buf.getvalue().encode()).hexdigest() and w.size == len(buf.getvalue())
    return buf.getvalue()


def test_csv_writer_bytes_are_those_of_the_plain_rule_on_a_sweep_chunk() -> None:
    from idapbc_cli.model.spec import load_spec
    from idapbc_cli.sweeps import points as pts
    from idapbc_cli.sweeps.run import evaluate, prepare

    src = pts.GridPoints((pts.parse_grid("k=100:1e5:40:log"), pts.parse_grid("X0=20:126:150")))
    first = {k: float(v[0]) for k, v in src.at(np.array([0])).items()}
    model = prepare(load_spec(PENDUBOT), src.names, first_point=first, correct=True, linearize=True)
    idx, vals = next(src.chunks((0, 1), 6000))
    cols = evaluate(model, idx, vals)
    kinds = {c.kind for c in cols}
    assert kinds == {"int", "float", "tri", "cat"}
    assert any(c.kind == "float" and np.isnan(c.values).any() for c in cols)  # X0 < 26: missing figures
    assert any(c.kind == "float" and len(np.unique(c.values)) * 4 < len(c.values) for c in cols)  # few values
    assert any(c.kind == "float" and len(np.unique(c.values)) * 4 >= len(c.values) for c in cols)  # distinct ones
    assert _written(cols) == _reference_csv(cols)


def test_csv_writer_bytes_on_synthetic_columns_quotes_nans_and_repeats() -> None:
    from idapbc_cli.sweeps.writers import Column

    rng = np.random.default_rng(3)
    n = 9000
    few = rng.choice(np.array([0.1, 1e16, -2.5e-7, np.nan, 3.0, 1e-5]), n)  # few distinct, NaN among them
    spread = rng.standard_normal(n) * 10.0 ** rng.integers(-20, 20, n)
    spread[rng.integers(0, n, 50)] = np.nan
    strided = np.tile(np.arange(1000, dtype=float) / 7, n // 1000)  # distinct in a slice, few in the chunk
    cols = [
        Column("index", "int", np.arange(n)),
        Column("few", "float", few),
        Column("spread", "float", spread),
        Column("strided", "float", strided),
        Column("ok", "tri", rng.integers(-1, 2, n).astype(np.int8)),
        Column("why", "cat", rng.integers(-1, 3, n), ("plain", 'a "quoted", text', "=1+1")),
    ]
    assert _written(cols) == _reference_csv(cols)
    assert _written(cols[:5]) == _reference_csv(cols[:5])  # no cell needs quoting: the joined path


def test_an_empty_parquet_shard_keeps_the_columns_and_merges(tmp_path: Path) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    parts, one = _parquet_shards(tmp_path, "k=100:20000:2:log", 3)  # shard 2/3 of 2 points: no rows
    empty = pq.read_table(parts[2])
    assert empty.num_rows == 0 and empty.schema.remove_metadata() == pq.read_table(one).schema.remove_metadata()
    out = tmp_path / "all.parquet"
    r = runner.invoke(app, ["merge", *map(str, parts), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_bytes() == one.read_bytes()


def test_a_csv_that_is_not_utf8_past_its_first_bytes_is_located(tmp_path: Path) -> None:
    text = _sweep(None).stdout.splitlines(True)
    bad = tmp_path / "bad.csv"
    bad.write_bytes("".join(text[:2]).encode() + b"1,\xff\xfe" + "".join(text[2:]).encode())  # inside line 3
    r = runner.invoke(app, ["merge", "--allow-missing-meta", str(bad)])
    assert r.exit_code == 2
    assert r.stderr == f"merge: {bad} is not UTF-8 text\n"
    big = tmp_path / "big.csv"  # past the first block the reader decodes, too
    rows = "".join(f"{i},1.0,pass,x,true\n" for i in range(3000))
    big.write_bytes(f"index,k,verdict,reason,feasible\n{rows}".encode() + b"3000,\xff,pass,x,true\n")
    r = runner.invoke(app, ["merge", "--allow-missing-meta", str(big)])
    assert r.exit_code == 2 and r.stderr == f"merge: {big} is not UTF-8 text\n", r.stderr
