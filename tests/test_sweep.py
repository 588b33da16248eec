"""Tests of ``idapbc sweep`` / ``idapbc merge`` (idapbc_cli.sweeps.prepare, sweep_eval, sweep).

Expected figures come from elsewhere than the code under test:

* the paper's Pendubot (IV.C, reproduced by systems/pendubot.yaml with X0 = 27):
  rho = 560/81, k > 16900*81/560 = 68445/28, case A1; docs/method.md: beta depends on
  X0 linearly, and the (15) bound equals the exact bound;
* the cable robot (IV.A, docs/method.md): beta = diag(0, 0, -m g / y_d), J symmetric,
  k1 > 0 and k2 > 0, feasible iff y_d < 0;
* ``idapbc check`` itself (check_system, sympy with exact rationals) at sampled
  points, as the second method for every vectorized figure;
* brute force (bisection on numpy's smallest eigenvalue) for the batched bound;
* itertools.product for the grid order.
"""

from __future__ import annotations

import csv
import importlib
import io
import itertools
import json
import math
import os
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from idapbc_cli.analysis import numeric as num
from idapbc_cli.analysis.check import CheckOptions, check_system
from idapbc_cli.base.errors import IdapbcError, UsageError
from idapbc_cli.cli import app
from idapbc_cli.model.spec import load_spec, parse_spec
from idapbc_cli.model.system import build_system
from idapbc_cli.sweeps import points as pts
from idapbc_cli.sweeps import writers as wr

sw = importlib.import_module("idapbc_cli.sweeps.run")  # the module; idapbc_cli.sweeps.run is ip.sweep

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
PENDUBOT = SYSTEMS / "pendubot.yaml"
CABLE = SYSTEMS / "cable_robot.yaml"
VTOL = SYSTEMS / "vtol.yaml"

runner = CliRunner()


def run(*args: str) -> object:
    return runner.invoke(app, list(args), catch_exceptions=False)


def exact(x: float) -> str:
    fr = Fraction(float(x))
    return f"{fr.numerator}/{fr.denominator}"


def rows_of(path: str, names: list[str], model_kw: dict | None = None, grids: list[str] | None = None,
            linearize: bool = False) -> tuple[sw.SweepModel, list[dict]]:
    spec = load_spec(path)
    src = pts.GridPoints([pts.parse_grid(g) for g in grids or []])
    first = next(iter(src.chunks((0, 1), 1)))[1]
    model = sw.prepare(spec, src.names, linearize=linearize,
                       first_point={k: float(v[0]) for k, v in first.items()}, **(model_kw or {}))
    idx, vals = next(src.chunks((0, 1), 10**6))
    return model, wr.as_rows(sw.evaluate(model, idx, vals))


# ---------------------------------------------------------------------------- grid syntax


@pytest.mark.parametrize(
    ("text", "name", "values"),
    [
        ("k=1:3:3", "k", [1.0, 2.0, 3.0]),
        ("k = 2 : 4 : 2", "k", [2.0, 4.0]),
        ("a1=0.5:0.5:1", "a1", [0.5]),
        ("k=7:100:1", "k", [7.0]),
        ("k=1:100:3:log", "k", [1.0, 10.0, 100.0]),
        ("k=1e2:1e4:3:log", "k", [100.0, 1000.0, 10000.0]),
        ("X0=-1:1:5", "X0", [-1.0, -0.5, 0.0, 0.5, 1.0]),
    ],
)
def test_grid_parsing_valid(text: str, name: str, values: list[float]) -> None:
    g = pts.parse_grid(text)
    assert g.name == name
    np.testing.assert_allclose(g.values(), values, rtol=1e-15)
    assert g.values()[0] == values[0] and g.values()[-1] == values[-1]  # endpoints exact


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("k", "--grid 'k': expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log"),
        ("k=1:2", "--grid 'k=1:2': expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log"),
        ("k=1:2:3:log:x", "--grid 'k=1:2:3:log:x': expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log"),
        ("=1:2:3", "--grid '=1:2:3': expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log"),
        ("2k=1:2:3", "--grid '2k=1:2:3': expected NAME=START:STOP:NUM or NAME=START:STOP:NUM:log"),
        ("k=a:2:3", "--grid 'k=a:2:3': START and STOP must be numbers, got 'a' and '2'"),
        ("k=1:inf:3", "--grid 'k=1:inf:3': START and STOP must be finite numbers"),
        ("k=nan:1:3", "--grid 'k=nan:1:3': START and STOP must be finite numbers"),
        ("k=1:2:0", "--grid 'k=1:2:0': NUM must be an integer >= 1, got '0'"),
        ("k=1:2:-4", "--grid 'k=1:2:-4': NUM must be an integer >= 1, got '-4'"),
        ("k=1:2:2.5", "--grid 'k=1:2:2.5': NUM must be an integer >= 1, got '2.5'"),
        ("k=1:2:3:lin", "--grid 'k=1:2:3:lin': the fourth field must be 'log' (leave it out for a linear grid), got 'lin'"),
        ("k=0:2:3:log", "--grid 'k=0:2:3:log': a log grid needs START > 0 and STOP > 0"),
        ("k=-1:2:3:log", "--grid 'k=-1:2:3:log': a log grid needs START > 0 and STOP > 0"),
        ("k=1:-2:3:log", "--grid 'k=1:-2:3:log': a log grid needs START > 0 and STOP > 0"),
    ],
)
def test_grid_parsing_errors(text: str, message: str) -> None:
    with pytest.raises(UsageError) as exc:
        pts.parse_grid(text)
    assert exc.value.message == message


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("1", "--shard '1': expected I/N with 0 <= I < N, e.g. 0/4"),
        ("a/2", "--shard 'a/2': expected I/N with 0 <= I < N, e.g. 0/4"),
        ("-1/2", "--shard '-1/2': expected I/N with 0 <= I < N, e.g. 0/4"),
        ("2/2", "--shard '2/2': need 0 <= I < N (I is 0-based), got I = 2, N = 2"),
        ("0/0", "--shard '0/0': need 0 <= I < N (I is 0-based), got I = 0, N = 0"),
    ],
)
def test_shard_parsing_errors(text: str, message: str) -> None:
    with pytest.raises(UsageError) as exc:
        pts.parse_shard(text)
    assert exc.value.message == message
    assert pts.parse_shard("3/4") == (3, 4)


def test_grid_order_last_fastest_and_shards_partition() -> None:
    grids = [pts.parse_grid("a=1:3:3"), pts.parse_grid("b=10:20:2"), pts.parse_grid("c=0:1:2")]
    src = pts.GridPoints(grids)
    expected = list(itertools.product([1.0, 2.0, 3.0], [10.0, 20.0], [0.0, 1.0]))
    got = []
    for idx, vals in src.chunks((0, 1), 5):  # several chunks
        got += list(zip(vals["a"], vals["b"], vals["c"], strict=True))
        assert idx.dtype == np.int64
    assert got == expected
    seen = []
    for i in range(3):
        for idx, vals in src.chunks((i, 3), 2):
            assert all(int(x) % 3 == i for x in idx)
            seen += [(int(x), (a, b, c)) for x, a, b, c in zip(idx, vals["a"], vals["b"], vals["c"], strict=True)]
    assert sorted(seen) == list(enumerate(expected))


def test_bad_names_are_usage_errors() -> None:
    spec = load_spec(PENDUBOT)
    cases = [
        (["q"], "--grid q: unknown name 'q' (parameters: c1, c2, c3, c4, c5, g, a1, b1, X0, lam, s, eu, em, ep, delta1, delta2, delta4; gains: k)"),
        (["k", "k"], "--grid k: 'k' is swept twice"),
    ]
    for names, message in cases:
        with pytest.raises(UsageError) as exc:
            sw.prepare(spec, names, first_point=dict.fromkeys(names, 1.0))
        assert exc.value.message == message
    with pytest.raises(UsageError) as exc:
        sw.prepare(spec, ["X0"], set_={"X0": "30"}, first_point={"X0": 30.0})
    assert exc.value.message == "--grid X0: 'X0' is both swept and fixed by --set"
    with pytest.raises(UsageError, match=r"--grid k: 'k' is swept twice"):
        pts.GridPoints([pts.parse_grid("k=1:2:2"), pts.parse_grid("k=3:4:2")])


def test_null_parameter_not_swept_and_partial_gains(tmp_path: Path) -> None:
    text = PENDUBOT.read_text().replace("  X0: 27 ", "  X0: null ")
    assert "X0: null" in text
    spec = parse_spec(text, "p.yaml")
    with pytest.raises(UsageError, match=r"parameter\(s\) X0 of p.yaml are null: sweep them"):
        sw.prepare(spec, ["k"])
    cable = CABLE.read_text()
    nogains = "\n".join(line for line in cable.splitlines() if not line.startswith("gains:"))
    with pytest.raises(UsageError, match=r"gains given for k1 but not for k2"):
        sw.prepare(parse_spec(nogains, "c.yaml"), ["k1"])
    # With the file's gains, sweeping k1 alone takes k2 = 10 from the file.
    model = sw.prepare(load_spec(CABLE), ["k1"])
    assert model.given and model.swept_gains == ("k1",)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("", "pts.csv:1:1: --points: the file is empty; expected a header of names"),
        ("k\n", "pts.csv:1:1: --points: the file has a header but no points"),
        ("k,k\n1,2\n", "pts.csv:1:1: --points: 'k' appears twice in the header"),
        ("k,2x\n1,2\n", "pts.csv:1:1: --points: header entry '2x' is not a name"),
        ("k,X0\n1,2\n3\n", "pts.csv:3:1: --points: the row has 1 values, the header has 2 names"),
        ("k,X0\n1,2\n3,abc\n", "pts.csv:3:1: --points: value 'abc' of 'X0' is not a number"),
        ("k,X0\n1,inf\n", "pts.csv:2:1: --points: value 'inf' of 'X0' is not finite"),
    ],
)
def test_points_file_errors(tmp_path: Path, content: str, message: str) -> None:
    p = tmp_path / "pts.csv"
    p.write_text(content)
    with pytest.raises(UsageError) as exc:
        pts.CsvPoints(p)
    assert exc.value.problems[0].format().replace(str(tmp_path) + os.sep, "") == message


def test_bad_grids_exit_2_with_reason() -> None:
    r = run("sweep", str(PENDUBOT), "--grid", "k=1:2:0")
    assert r.exit_code == 2
    assert "--grid 'k=1:2:0': NUM must be an integer >= 1, got '0'" in r.stderr
    assert r.stdout == ""
    r = run("sweep", str(PENDUBOT), "--grid", "zz=1:2:2")
    assert r.exit_code == 2 and "unknown name 'zz'" in r.stderr
    r = run("sweep", str(PENDUBOT), "--grid", "k=0:2:3:log")
    assert r.exit_code == 2 and "a log grid needs START > 0 and STOP > 0" in r.stderr
    r = run("sweep", str(PENDUBOT))
    assert r.exit_code == 2 and "give at least one --grid" in r.stderr
    r = run("sweep", str(PENDUBOT), "--grid", "k=1:2:2", "--shard", "1/1")
    assert r.exit_code == 2 and "need 0 <= I < N" in r.stderr
    r = run("sweep", str(PENDUBOT), "--grid", "k=1:2:2", "--format", "xml")
    assert r.exit_code == 2 and "--format 'xml'" in r.stderr


# ---------------------------------------------------------------------------- independent figures


def test_pendubot_paper_figures_over_k() -> None:
    """X0 = 27 is the paper's example: rho = 560/81, k > 68445/28, case A1, every k."""
    _, rows = rows_of(str(PENDUBOT), ["k"], grids=["k=100:1e5:7:log"])
    for r in rows:
        assert r["case"] == "A1" and r["cases"] == "A1"
        assert math.isclose(r["rho"], 560 / 81, rel_tol=1e-12)
        assert math.isclose(r["bound_k"], 68445 / 28, rel_tol=1e-12)
        assert math.isclose(r["bound15"], 68445 / 28, rel_tol=1e-12)
        assert r["feasible"] is True
        # given gain k: (8) holds iff k > 68445/28
        assert r["gains_ok"] is (r["k"] > 68445 / 28)
        assert r["warnings"] == "eta-not-exact"


def test_pendubot_beta_linear_in_X0() -> None:
    """beta = [[-550, -420], [-420, -290]] at X0 = 27 and moves linearly with X0 (docs/method.md:
    the second row of M_d is proportional to [-b1, a1]); so do rho and the (15) bound's det."""
    _, rows = rows_of(str(PENDUBOT), ["X0"], grids=["X0=26:35:10"])
    rhos = [r["rho"] for r in rows]
    diffs = np.diff(rhos)
    np.testing.assert_allclose(diffs, diffs[0], rtol=1e-9)
    at27 = next(r for r in rows if r["X0"] == 27.0)
    assert math.isclose(at27["rho"], 560 / 81, rel_tol=1e-12)
    assert math.isclose(at27["bound_k"], 68445 / 28, rel_tol=1e-12)


def test_cable_robot_figures() -> None:
    """beta = diag(0, 0, -m g / y_d): feasible iff y_d < 0, with k1 > 0 and k2 > 0; J symmetric."""
    _, rows = rows_of(str(CABLE), ["y_d"], grids=["y_d=-2:1:4"])  # -2, -1, 0, 1
    by = {r["y_d"]: r for r in rows}
    for yd in (-2.0, -1.0):
        r = by[yd]
        assert r["feasible"] is True and r["bound_k1"] == 0.0 and r["bound_k2"] == 0.0
        assert math.copysign(1.0, r["bound_k1"]) == 1.0  # printed as 0.0, not -0.0
        assert r["eta_skew_norm"] == 0.0 and r["warnings"] is None
        assert r["lmi"] == "feasible"
        assert r["reason"] == "theorem-1" and r["verdict"] == "pass"  # eta exact: Theorem 1 applies
    assert by[0.0]["failed_check"] is not None  # y_d = 0: G_perp = (0, 0, 0) at q_d
    assert by[1.0]["feasible"] is False and by[1.0]["verdict"] == "fail" and by[1.0]["reason"] == "infeasible"


def test_exact_bound_batch_against_bisection() -> None:
    rng = np.random.default_rng(7)
    A, B = [], []
    for n in (2, 3, 3, 4):
        for _ in range(3):
            g = rng.normal(size=n)
            h = rng.normal(size=n)
            A.append(np.outer(g, g) + (np.outer(h, h) if n == 4 else 0))  # rank one, rank two for n = 4
            b = rng.normal(size=(n, n))
            B.append((b + b.T) + {2: 0, 3: 4, 4: 3}[n] * np.eye(n))
    for a, b in zip(A, B, strict=True):
        feas, ks = num.exact_bound(a[None], b[None])
        n = a.shape[0]

        def lam(k: float, a: np.ndarray = a, b: np.ndarray = b) -> float:
            return float(np.linalg.eigvalsh(k * a + b)[0])

        if not feas[0]:
            assert max(lam(k) for k in (1e3, 1e6, 1e9)) <= 1e-6  # no gain makes it positive
            continue
        lo, hi = -1e6, 1e6
        assert lam(hi) > 0
        for _ in range(200):
            mid = (lo + hi) / 2
            lo, hi = (lo, mid) if lam(mid) > 0 else (mid, hi)
        assert math.isclose(ks[0], hi, rel_tol=1e-7, abs_tol=1e-7), (n, ks[0], hi)
    # Finsler on the same data agrees with the one-gain feasibility
    fin = num.finsler([np.array(A[:3])], np.array(B[:3]))
    feas, _ = num.exact_bound(np.array(A[:3]), np.array(B[:3]))
    assert list(fin) == list(feas)


# ---------------------------------------------------------------------------- against check


def _compare(path: Path, grids: list[str], pick: list[int], *, linearize: bool = True, set_: dict | None = None) -> int:
    spec = load_spec(path)
    src = pts.GridPoints([pts.parse_grid(g) for g in grids])
    first = next(iter(src.chunks((0, 1), 1)))[1]
    model = sw.prepare(spec, src.names, set_=set_ or {}, linearize=linearize,
                       first_point={k: float(v[0]) for k, v in first.items()})
    idx, vals = next(src.chunks((0, 1), 10**6))
    rows = wr.as_rows(sw.evaluate(model, idx, vals))
    compared = 0
    for k in pick:
        row = rows[k]
        over = dict(set_ or {})
        over.update({nm: exact(vals[nm][k]) for nm in model.swept_params})
        gains = {nm: exact(vals[nm][k]) for nm in model.swept_gains}
        res = check_system(build_system(spec, over), CheckOptions(set=over, gains=gains, linearize=linearize))
        failed = next((c.id for c in res.checks if c.status.value == "fail"), None)
        assert row["failed_check"] == failed, (k, row, res.reason)
        if linearize:
            assert row["verdict"] == res.verdict.value, (k, row["reason"], res.reason)
        if failed is not None:
            continue
        compared += 1
        assert row["feasible"] is res.feasible
        if "case" in row:
            assert row["case"] == res.case and row["cases"] == ";".join(res.cases)
            assert math.isclose(row["rho"], res.rho, rel_tol=1e-9)
        for g, b in res.bounds.items():
            if b.lower is None:
                assert row[f"bound_{g}"] is None
            else:
                assert math.isclose(row[f"bound_{g}"], b.lower, rel_tol=1e-9, abs_tol=1e-12), (g, row, b)
        assert math.isclose(row["eta_skew_norm"], res.eta_skew_norm, rel_tol=1e-9, abs_tol=1e-12)
        if res.given_min_eig is not None:
            assert math.isclose(row["min_eig"], res.given_min_eig, rel_tol=1e-9, abs_tol=1e-9)
            assert row["gains_ok"] is res.given_ok
        if res.lmi is not None:
            assert row["lmi"] == res.lmi.outcome.value
        lin = res.linearization
        if linearize and lin is not None:
            assert row["linearization"] == lin.verdict.value
            scale = max(1.0, max(abs(z) for z in lin.eigenvalues))
            assert abs(row["max_re"] - lin.max_real_part) <= 1e-9 * scale
            for g, v in lin.gains.items():
                assert math.isclose(row[f"probe_{g}"], v, rel_tol=1e-9)
        if not linearize and res.verdict.value == "pass":
            # (8) alone: the sweep passes only where Theorem 1 applies (eta exact).
            exact_eta = not any(w.code == "eta-not-exact" for w in res.warnings)
            assert row["reason"] == ("theorem-1" if exact_eta else "not-sufficient")
    return compared


def test_pendubot_sweep_equals_check_at_sampled_points() -> None:
    # X0 = 20 (M_d^-1 not positive definite), 27 (the paper), 44; k below and above the bound.
    n = _compare(PENDUBOT, ["X0=20:44:4", "k=1000:20000:3:log"], [0, 4, 5, 8, 11])
    assert n >= 3


def test_pendubot_a1_sweep_equals_check_without_linearization() -> None:
    # a1 moves b1 (b1 = -(c1 + c2)/c2 a1) and lam; figures only, no linearization.
    assert _compare(PENDUBOT, ["a1=0.5:2:4"], [0, 1, 2, 3], linearize=False) >= 2


def test_cable_robot_lmi_sweep_equals_check() -> None:
    # Several gains: Finsler batched, the cached Parameter LMI per point, exact per-gain infima.
    assert _compare(CABLE, ["y_d=-2:-0.5:2", "m=0.5:2:2"], [0, 3]) == 2


def test_vtol_swept_gains_equal_check() -> None:
    # k1 > 567018/330625 = 1.715 is needed (systems/vtol.yaml): 0.5 violates, 2.5 and 4 satisfy (8).
    model, rows = rows_of(str(VTOL), ["k1", "k2"], grids=["k1=0.5:4:3", "k2=10:10:1"])
    assert [r["gains_ok"] for r in rows] == [False, True, True]
    assert [r["reason"] for r in rows][0] == "gains-violate"
    assert math.isclose(rows[0]["bound_k1"], 567018 / 330625, rel_tol=1e-9)
    assert _compare(VTOL, ["k1=0.5:4:3", "k2=10:10:1"], [0, 1]) == 2


# ---------------------------------------------------------------------------- output, shards, merge


def _sweep(tmp: Path, name: str, *extra: str, grids: tuple[str, ...] = ("k=1000:20000:4:log", "X0=20:60:3")) -> Path:
    out = tmp / name
    args = ["sweep", str(PENDUBOT)]
    for g in grids:
        args += ["--grid", g]
    r = run(*args, "--spot-checks", "1", "-o", str(out), *extra)
    assert r.exit_code == 0, r.stderr
    return out


def test_shards_merge_to_one_run_csv(tmp_path: Path) -> None:
    one = _sweep(tmp_path, "one.csv", "--linearize")
    parts = [_sweep(tmp_path, f"s{i}.csv", "--linearize", "--shard", f"{i}/3") for i in range(3)]
    with parts[1].open() as fh:
        idx = [int(r["index"]) for r in csv.DictReader(ln for ln in fh if not ln.startswith("#"))]
    assert idx == [1, 4, 7, 10]  # index % 3 == 1, global indices
    r = run("merge", str(parts[2]), str(parts[0]), str(parts[1]), "-o", str(tmp_path / "all.csv"))
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "all.csv").read_bytes() == one.read_bytes()
    # a missing shard is reported, not silently merged
    r = run("merge", str(parts[0]), str(parts[1]))
    assert r.exit_code == 2 and "the sweep has 3 shards; missing: 2/3" in r.stderr
    r = run("merge", str(parts[0]), str(parts[0]))
    assert r.exit_code == 2 and "are both shard 0/3" in r.stderr


def test_shards_merge_to_one_run_json(tmp_path: Path) -> None:
    one = _sweep(tmp_path, "one.json", "--format", "json")
    parts = [_sweep(tmp_path, f"s{i}.json", "--format", "json", "--shard", f"{i}/2") for i in range(2)]
    r = run("merge", str(parts[1]), str(parts[0]), "-o", str(tmp_path / "all.json"))
    assert r.exit_code == 0, r.stderr
    assert (tmp_path / "all.json").read_bytes() == one.read_bytes()
    doc = json.loads(one.read_text())
    assert doc["schema"] == "idapbc.sweep/1" and doc["points"] == 12
    v = doc["summary"]["verdicts"]
    rows = doc["rows"]
    assert v["pass"] + v["fail"] + v["inconclusive"] == len(rows) == 12
    assert doc["summary"]["model_failed"] == sum(r["failed_check"] is not None for r in rows) == 4  # X0 = 20


def test_chunking_and_points_file_do_not_change_rows(tmp_path: Path) -> None:
    whole = _sweep(tmp_path, "whole.csv")
    small = _sweep(tmp_path, "small.csv", "--chunk", "5")
    assert small.read_bytes() == whole.read_bytes()
    pts = tmp_path / "pts.csv"
    with whole.open() as fh:
        rows = list(csv.DictReader(ln for ln in fh if not ln.startswith("#")))
    pts.write_text("k,X0\n" + "".join(f"{r['k']},{r['X0']}\n" for r in rows))
    r = run("sweep", str(PENDUBOT), "--points", str(pts), "--spot-checks", "1", "-o", str(tmp_path / "p.csv"))
    assert r.exit_code == 0, r.stderr
    # the same rows; only the identity line differs (another point source), and so the
    # digest line, which covers every byte before it
    p_head, *p_rows, p_digest = (tmp_path / "p.csv").read_text().splitlines()
    w_head, *w_rows, w_digest = whole.read_text().splitlines()
    assert p_rows == w_rows and p_head != w_head and p_digest != w_digest


def test_markdown_output(tmp_path: Path) -> None:
    r = run("sweep", str(PENDUBOT), "--grid", "k=1000:4000:2", "--format", "md", "--spot-checks", "0")
    assert r.exit_code == 0
    lines = r.stdout.splitlines()
    assert lines[0].startswith("# Sweep of pendubot")
    header = next(line for line in lines if line.startswith("| index"))
    assert "| rho |" in header and "| bound_k |" in header
    body = [line for line in lines if re.match(r"\| \d+ \|", line)]
    assert len(body) == 2 and "| 6.91358 |" in body[0] and "| 2444.46 |" in body[0]
    assert lines[-1].startswith("2 points:")


def test_require_exit_codes_and_failing_points_on_stderr() -> None:
    # 25 gains below the bound 2444.46: every point violates (8).
    r = run("sweep", str(PENDUBOT), "--grid", "k=100:2000:25", "--require", "pass")
    assert r.exit_code == 1
    shown = [line for line in r.stderr.splitlines() if line.startswith("  point ")]
    assert len(shown) == 20
    assert "--require pass: 25 point(s) fall short; the first 20:" in r.stderr
    assert shown[0] == "  point 0 (k = 100): fail (gains-violate; feasible)"
    assert r.stdout.splitlines()[1].startswith("index,k,verdict")  # the rows still go to stdout
    # the same points are all feasible (a gain exists): --require feasible passes
    r = run("sweep", str(PENDUBOT), "--grid", "k=100:2000:25", "--require", "feasible")
    assert r.exit_code == 0 and "fall short" not in r.stderr
    # M_d^-1 not positive definite at X0 = 20: not feasible
    r = run("sweep", str(PENDUBOT), "--grid", "X0=20:27:2", "--require", "feasible", "--spot-checks", "0")
    assert r.exit_code == 1
    assert "  point 0 (X0 = 20): fail (model:Md_pd; feasibility undecided)" in r.stderr
    r = run("sweep", str(PENDUBOT), "--grid", "k=1:2:2", "--require", "always")
    assert r.exit_code == 2 and "--require 'always': expected feasible or pass" in r.stderr


def test_merge_require(tmp_path: Path) -> None:
    parts = [_sweep(tmp_path, f"s{i}.csv", "--shard", f"{i}/2", grids=("k=100:2000:3",)) for i in range(2)]
    r = run("merge", str(parts[0]), str(parts[1]), "--require", "pass")
    assert r.exit_code == 1 and "3 point(s) fall short" in r.stderr
    r = run("merge", str(parts[0]), str(parts[1]), "--require", "feasible")
    assert r.exit_code == 0


def test_atomic_output_on_interrupt(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "sweep.csv"
    calls = {"n": 0}
    original = wr.CsvWriter.rows

    def interrupted(self: wr.CsvWriter, cols: list) -> None:
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        original(self, cols)

    monkeypatch.setattr(wr.CsvWriter, "rows", interrupted)
    # --deadline 0: in this process, so that the calls are counted here (the second run
    # below goes through the deadline's worker, which raises the interrupt back here).
    r = run("sweep", str(PENDUBOT), "--grid", "k=100:2000:12", "--chunk", "4", "-o", str(out), "--deadline", "0")
    assert r.exit_code == 130 and "interrupted" in r.stderr
    assert calls["n"] == 2
    assert not out.exists()
    assert os.listdir(tmp_path) == []  # the temporary file is gone too
    # an existing file is left as it was
    out.write_text("previous\n")
    calls["n"] = 0
    r = run("sweep", str(PENDUBOT), "--grid", "k=100:2000:12", "--chunk", "4", "-o", str(out))
    assert r.exit_code == 130
    assert out.read_text() == "previous\n" and os.listdir(tmp_path) == ["sweep.csv"]


def test_atomic_output_on_error_and_success(tmp_path: Path) -> None:
    target = tmp_path / "x.txt"
    with pytest.raises(IdapbcError):
        with wr.atomic_output(target) as fh:
            fh.write("half")
            raise UsageError("boom")
    assert os.listdir(tmp_path) == []
    with wr.atomic_output(target) as fh:
        fh.write("whole\n")
    assert target.read_text() == "whole\n" and os.listdir(tmp_path) == ["x.txt"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask  # like a plain open(), not mkstemp's 0600


def test_stdout_stream_and_json_rows_parse() -> None:
    buf = io.StringIO()
    req = sw.SweepRequest(path=PENDUBOT, grids=(pts.parse_grid("k=1000:3000:3"),), fmt=wr.Format.JSON, spot=0)
    outcome = sw.run_sweep(req, stdout=buf)
    doc = json.loads(buf.getvalue())
    assert [r["k"] for r in doc["rows"]] == [1000.0, 2000.0, 3000.0]
    assert outcome.summary == doc["summary"] and outcome.evaluated == 3
    assert doc["summary"]["cases"] == {"A1": 3}


def test_linearization_redecides_only_ambiguous_points(monkeypatch: pytest.MonkeyPatch) -> None:
    """A_cl with a coupling d = 1e-10 between a damped and an undamped mode: float64 says
    max Re = +1e-16 (noise), the 50-digit spectrum says about -d^2/6. That is far inside
    the float band sqrt(eps) |A|, below what the sweep's float data resolve, so the sweep
    calls it marginal (never hurwitz, docs/method.md, "Linearized closed loop") and records
    the 50-digit max Re. Clear-cut points (a negative stiffness; a strong coupling to the
    damped coordinate) are decided in float64 without mpmath."""
    import idapbc_cli.analysis.closed_loop as cl

    calls: list[float] = []
    real_assess = cl.assess

    def counting(A, gains, Kv):  # type: ignore[no-untyped-def]
        calls.append(1.0)
        return real_assess(A, gains, Kv)

    monkeypatch.setattr(cl, "assess", counting)
    d = 1e-10
    H = np.array([[[1.0, d], [d, 2.0]], [[1.0, 0.0], [0.0, -1.0]], [[2.0, 1.0], [1.0, 2.0]]])
    N = len(H)
    G = np.tile(np.array([[1.0], [0.0]]), (N, 1, 1))
    Gp = np.tile(np.array([[0.0, 1.0]]), (N, 1, 1))
    blk = {
        "M": np.tile(np.eye(2), (N, 1, 1)), "Md": np.tile(np.eye(2), (N, 1, 1)),
        "G": G, "Gp": Gp, "Jg": np.zeros((N, 1, 2)), "Kv": np.ones((N, 1, 1)),
    }

    class Stub:
        n, gains = 2, ("k",)

    codes, mre = sw.linearize_points(Stub(), blk, [H], {"k": np.ones(N)}, np.arange(N))  # type: ignore[arg-type]
    want = [real_assess(cl.linearize(blk["M"][i], blk["Md"][i], G[i], Gp[i], blk["Jg"][i], H[i], [[1.0]]), {"k": 1.0}, [[1.0]]) for i in range(N)]
    assert [w.verdict.value for w in want] == ["hurwitz", "unstable", "hurwitz"]
    assert [sw.LIN_VERDICTS[c] for c in codes] == ["marginal", "unstable", "hurwitz"]
    assert float(np.max(np.linalg.eigvals(cl.linearize(np.eye(2), np.eye(2), G[0], Gp[0], np.zeros((1, 2)), H[0], [[1.0]])).real)) > 0
    assert mre[0] == want[0].max_real_part < 0
    assert len(calls) == 1  # only the ambiguous point went to mpmath
