"""``idapbc merge`` takes only shards as the sweep wrote them (issue 23, "merge takes edited shards").

Each shard carries a digest of its content (README, "sweep, merge and report"): in CSV
the last line, ``# idapbc.sweep/1 digest=sha256:HEX``, the sha256 of every byte before
it; in JSON the key ``digest``, the sha256 of the lines ``json.dumps(key): json.dumps(value)``
of its metadata and ``json.dumps(row)`` of its rows.  The digests are recomputed here from
that definition (hashlib on the bytes), not with the package's code, so a test can forge
a shard whose digest matches and reach the checks that come after the digest: each
shard's indices are those of its ``I/N``, a JSON index is an integer, and a CSV cell a
spreadsheet would run as a formula is neutralised.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from idapbc_cli.cli import app
from idapbc_cli.sweeps.writers import csv_text

ROOT = Path(__file__).resolve().parents[1]
PENDUBOT = ROOT / "systems" / "pendubot.yaml"
GRID = "k=100:20000:5:log"  # points 0..4; the bound is 2444.46 (tests/test_sweep.py): 0, 1, 2 fail
runner = CliRunner()


def _shards(tmp: Path, fmt: str) -> list[Path]:
    out = []
    for i in range(2):
        p = tmp / f"s{i}.{fmt}"
        r = runner.invoke(app, ["sweep", str(PENDUBOT), "--grid", GRID, "--spot-checks", "1", "--format", fmt,
                                "--shard", f"{i}/2", "-o", str(p)])
        assert r.exit_code == 0, r.stderr
        out.append(p)
    return out


def _merge(*paths: Path) -> Any:
    return runner.invoke(app, ["merge", *map(str, paths)])


def _resign_csv(path: Path, lines: list[str]) -> None:
    """Write ``lines`` (without a digest line) and the digest line they need."""
    body = "".join(lines).encode()
    path.write_bytes(body + f"# idapbc.sweep/1 digest=sha256:{hashlib.sha256(body).hexdigest()}\n".encode())


def _resign_json(path: Path, doc: dict[str, Any]) -> None:
    h = hashlib.sha256()
    for k, v in doc.items():
        if k not in ("rows", "summary", "digest"):
            h.update(f"{json.dumps(k)}: {json.dumps(v)}\n".encode())
    for r in doc["rows"]:
        h.update((json.dumps(r) + "\n").encode())
    doc["digest"] = f"sha256:{h.hexdigest()}"
    path.write_text(json.dumps(doc))


def test_the_digest_is_the_sha256_of_the_bytes_before_it(tmp_path: Path) -> None:
    for p in _shards(tmp_path, "csv"):
        data = p.read_bytes()
        body, last = data[: data.rindex(b"#")], data[data.rindex(b"#") :]
        assert last == f"# idapbc.sweep/1 digest=sha256:{hashlib.sha256(body).hexdigest()}\n".encode()
    for p in _shards(tmp_path, "json"):
        doc = json.loads(p.read_text())
        given = doc["digest"]
        _resign_json(p, doc)
        assert json.loads(p.read_text())["digest"] == given


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_an_edited_row_is_refused_before_anything_is_written(tmp_path: Path, fmt: str) -> None:
    s0, s1 = _shards(tmp_path, fmt)
    text = s0.read_text()
    if fmt == "csv":
        # a fail turned into a pass (point 0, k = 100 < 2444.46)
        edited = text.replace("\n0,100.0,fail,", "\n0,100.0,pass,")
    else:
        edited = text.replace('"index": 0, "k": 100.0, "verdict": "fail"', '"index": 0, "k": 100.0, "verdict": "pass"')
    assert edited != text
    s0.write_text(edited)
    r = _merge(s0, s1)
    assert r.exit_code == 2
    assert r.stderr == f"merge: {s0} was edited after the sweep wrote it: its content does not match its digest\n"
    assert r.stdout == ""  # no row reached stdout before the refusal
    # a row relabelled (point 2 given k = 4000): the same
    s0.write_text(text.replace("\n2,1414.213562373095,", "\n2,4000.0,") if fmt == "csv"
                  else text.replace('"index": 2, "k": 1414.213562373095', '"index": 2, "k": 4000.0'))
    assert s0.read_text() != text
    r = _merge(s0, s1)
    assert r.exit_code == 2 and "was edited after the sweep wrote it" in r.stderr, r.stderr
    s0.write_text(text)
    assert _merge(s0, s1).exit_code == 0  # the untouched shards merge


def test_csv_text_after_the_digest_line_and_a_missing_digest_are_refused(tmp_path: Path) -> None:
    s0, s1 = _shards(tmp_path, "csv")
    text = s1.read_text()
    s1.write_text(text + "5,1.0,pass\n")
    r = _merge(s0, s1)
    assert r.exit_code == 2
    assert r.stderr == f"merge: {s1}: text after its digest line (the last line of a shard)\n"
    s1.write_text(text.replace("digest=sha256:", "digest=sha256:0"))
    r = _merge(s0, s1)
    assert r.stderr.startswith(f"merge: {s1} is truncated or malformed: its digest 'sha256:0"), r.stderr


def test_csv_rows_moved_to_another_shard_are_refused(tmp_path: Path) -> None:
    # Point 2 (index % 2 == 0) moved from shard 0/2 into shard 1/2, both digests and row
    # counts made to match: the indices no longer are those of each shard's I/N.
    s0, s1 = _shards(tmp_path, "csv")
    l0, l1 = s0.read_text().splitlines(True)[:-1], s1.read_text().splitlines(True)[:-1]
    moved = next(ln for ln in l0 if ln.startswith("2,"))
    l0.remove(moved)
    l1.insert(3, moved)  # identity, header, point 1, point 2, point 3
    l0[0] = l0[0].replace("rows=3", "rows=2")
    l1[0] = l1[0].replace("rows=2", "rows=3")
    _resign_csv(s0, l0)
    _resign_csv(s1, l1)
    r = _merge(s0, s1)
    assert r.exit_code == 2
    assert r.stderr == f"merge: {s1}:4: point 2 is not in shard 1/2 (its index % 2 is 0)\n"


def test_a_formula_cell_is_neutralised_in_the_merged_csv(tmp_path: Path) -> None:
    s0, s1 = _shards(tmp_path, "csv")
    lines = s0.read_text().splitlines(True)[:-1]
    formula = '=HYPERLINK("http://example.com/x","click")'
    rows = list(csv.reader(io.StringIO("".join(lines[1:]))))
    rows[1][rows[0].index("reason")] = formula
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    _resign_csv(s0, [lines[0], buf.getvalue()])
    r = _merge(s0, s1)
    assert r.exit_code == 0, r.stderr
    got = list(csv.reader(ln for ln in io.StringIO(r.stdout) if not ln.startswith("#")))
    header = got[0]
    assert got[1][header.index("reason")] == "'" + formula
    # numbers that start with '-' stay numbers: the min_eig of point 0 is -731.2999526467022
    assert got[1][header.index("min_eig")] == "-731.2999526467022"


@pytest.mark.parametrize(
    ("cell", "safe"),
    [
        ("=1+1", "'=1+1"), ("+cmd", "'+cmd"), ("-x", "'-x"), ("@SUM(A1)", "'@SUM(A1)"), ("\tx", "'\tx"),
        ("-1.5e-3", "-1.5e-3"), ("+2", "+2"), ("-inf", "-inf"), ("gains-violate", "gains-violate"), ("", ""),
    ],
)
def test_csv_text(cell: str, safe: str) -> None:
    assert csv_text(cell) == safe


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d["rows"][0].__setitem__("index", 1.5), "rows[0]: the index 1.5 is not an integer"),
        (lambda d: d["rows"][0].__setitem__("index", True), "rows[0]: the index true is not an integer"),
        (lambda d: d["rows"][0].__setitem__("index", "0"), 'rows[0]: the index "0" is not an integer'),
        (lambda d: d["rows"][0].pop("index"), "rows[0] is not a row object with the keys of 'columns'"),
        (lambda d: d["rows"].__setitem__(0, 7), "rows[0] is not a row object with the keys of 'columns'"),
        (lambda d: d["rows"][1].__setitem__("index", 3), "rows[1]: point 3 is not in shard 0/2 (its index % 2 is 1)"),
        (lambda d: d["rows"][2].__setitem__("index", 6), "rows[2]: point 6 is not in the sweep of 5 points"),
        (lambda d: d["rows"][0].__setitem__("verdict", "PASS"), "rows[0]: the verdict or feasible value is not one"),
        (lambda d: d["sweep"].__setitem__("shard", 0), "the sweep identity is malformed"),
        (lambda d: d["sweep"].__setitem__("shard", "0/0"), "the sweep identity is malformed (shard 0/0)"),
        (lambda d: d.__setitem__("columns", ["index"]), "is not a sweep output (its columns lack verdict, reason"),
    ],
)
def test_malformed_json_shards_are_located_input_errors(tmp_path: Path, edit: Any, message: str) -> None:
    s0, s1 = _shards(tmp_path, "json")
    doc = json.loads(s0.read_text())
    edit(doc)
    _resign_json(s0, doc)
    r = _merge(s0, s1)
    assert r.exit_code == 2, r.output
    assert r.stderr.startswith(f"merge: {s0}") and message in r.stderr, r.stderr


@pytest.mark.parametrize(
    "doc", ['{}', '{"schema": "idapbc.sweep/1", "rows": [], "sweep": 3}', '{"schema": "idapbc.sweep/1", "rows": 5}'],
)
def test_json_shards_that_are_not_sweep_objects(tmp_path: Path, doc: str) -> None:
    s0, s1 = _shards(tmp_path, "json")
    s0.write_text(doc)
    r = _merge(s0, s1)
    assert r.exit_code == 2, r.output
    assert r.stderr.startswith(f"merge: {s0} ") and "Traceback" not in r.output


def test_shards_that_are_a_bare_number(tmp_path: Path) -> None:
    # "5" is not JSON an object begins: read as CSV, and it has no identity line
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text("5")
    b.write_text("6")
    r = _merge(a, b)
    assert r.exit_code == 2
    assert r.stderr == f"merge: {a} does not begin with the '# idapbc.sweep/1 ...' identity line of a sweep shard\n"
