"""Parity of the corrected design: ``sweep --correct`` against the exact correction route.

The sweep computes the minimum-norm C by the batched least-norm solve (floats,
N = chunk) and judges the corrected design through the shared numeric core.
The exact route is ``check --correct``: :func:`idapbc_cli.analysis.correction.correct`
(rational least squares) and check's one pipeline on the corrected law
(:func:`idapbc_cli.analysis.check.check_corrected`, docs/method.md, "The exactness
correction").  At seeded random points of n - m = 1 designs (the parity test's
generator) and of every systems/ file, the two agree on the verdict, the reason,
C, the bounds and the largest real part (1e-9 relative).

The figures pinned by hand come from docs/method.md (Pendubot, the paper's
numbers): C = [1300/53, -2340/53], k > 36855/53, and at k = 2 * 36855/53 the
corrected loop is hurwitz with max Re ~ -0.0979.
"""

from __future__ import annotations

import importlib
import json
import math
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, assume, given, settings
from test_parity import Design, _close, _exact, _in_the_float_band, designs
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckOptions, analyse, check_system
from idapbc_cli.analysis.condition import condition_matrices
from idapbc_cli.base.exact import to_numpy
from idapbc_cli.cli import app
from idapbc_cli.model.spec import load_spec, parse_spec
from idapbc_cli.model.system import build_system
from idapbc_cli.sweeps import points as pts
from idapbc_cli.sweeps import writers as wr

sw = importlib.import_module("idapbc_cli.sweeps.run")  # the module; idapbc_cli.sweeps.run is ip.sweep

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = ROOT / "systems"
runner = CliRunner()


def _lower(lo: Any) -> float | None:
    if lo is None:
        return None
    return float(sp.N(lo, 30)) if isinstance(lo, sp.Basic) else float(lo)


def _near_singular(beta_c: np.ndarray, alphas: list[np.ndarray], gains: dict[str, float], names: list[str]) -> bool:
    """sum k_i alpha_i + beta_C within 1e-9 of singular: float and exact may differ there."""
    C = beta_c + sum(gains[g] * a for g, a in zip(names, alphas, strict=True))
    ev = np.linalg.eigvalsh((C + C.T) / 2)
    return bool(abs(ev[0]) <= 1e-9 * max(1.0, float(np.max(np.abs(ev)))))


def _agree(spec_text_or_path: str | Path, over: dict[str, str], row: dict[str, Any],
           given_gains: dict[str, str] | None) -> None:
    """The sweep row against ``check --correct`` at the row's point."""
    spec = load_spec(spec_text_or_path) if isinstance(spec_text_or_path, Path) else parse_spec(spec_text_or_path, "<drawn>")
    system = build_system(spec, over)
    res = check_system(system, CheckOptions(set=over, gains=given_gains or {}, correct=True))
    a = res.correction
    assert a is not None and a.exists  # n - m = 1: a correction always exists
    assert row["corrected"] is True
    Cf = a.correction.C_float()
    for i in range(Cf.shape[0]):
        for j in range(Cf.shape[1]):
            assert _close(row[f"C_{i + 1}_{j + 1}"], float(Cf[i, j]), max(1.0, float(np.max(np.abs(Cf))))), (row, Cf)
    r = a.result
    names = list(r.gains)
    for g, b in r.bounds.items():
        assert _close(row[f"bound_{g}"], b.lower, max(1.0, abs(b.lower or 0.0))), (g, row[f"bound_{g}"], b)
    lin = r.linearization
    code = res.reason_code
    if lin is not None and row["linearization"] != lin.verdict.value:
        # Inside the float band of zero the sweep is never hurwitz (test_parity.py).
        assert row["linearization"] != "hurwitz", (row, lin)
        assert _in_the_float_band(row["max_re"], r), (row, lin)
        assert row["verdict"] != "pass" or res.verdict.value == "pass", (row, res.reason)
    elif r.given_gains is not None and _near_singular(
        to_numpy(a.correction.beta), [to_numpy(r.matrices.alpha[g]) for g in names], r.given_gains, names
    ):
        # C(k) > 0 decided exactly by check, within REL_TOL of singular in floats: only a
        # fail that check calls gains-violate may be a pass or a linearization verdict in floats.
        assert row["verdict"] == res.verdict.value or code == "gains-violate" or row["reason"] == "gains-violate"
    else:
        assert (row["verdict"], row["reason"]) == (res.verdict.value, code), (row, res.reason)
    if lin is not None and row["max_re"] is not None:
        scale = max(1.0, max(abs(z) for z in lin.eigenvalues))
        assert _close(row["max_re"], lin.max_real_part, scale), (row["max_re"], lin.max_real_part)


def _rows(spec_text: str, names: list[str], vals: dict[str, np.ndarray],
          fixed: dict[str, str] | None = None) -> list[dict[str, Any]]:
    spec = parse_spec(spec_text, "<drawn>")
    first = {k: float(v[0]) for k, v in vals.items()}
    model = sw.prepare(spec, names, gains=fixed, linearize=True, first_point=first, correct=True)
    idx = np.arange(len(next(iter(vals.values()))), dtype=np.int64)
    return wr.as_rows(sw.evaluate(model, idx, vals))


@settings(max_examples=40, derandomize=True, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(designs())
def test_sweep_correct_agrees_with_the_exact_correction(d: Design) -> None:
    spec = parse_spec(d.yaml, "<drawn>")
    system0 = build_system(spec, {})
    assume(system0.n - system0.m == 1)  # a correction always exists (docs/method.md)
    src = pts.GridPoints([pts.parse_grid(g) for g in d.grids])
    idx, vals = next(src.chunks((0, 1), 10))
    params = {nm for nm, _, _ in spec.parameters}
    fixed = dict(d.fixed_gains)
    rows = _rows(d.yaml, list(src.names), vals, fixed)
    for k in range(len(idx)):
        over = {nm: _exact(vals[nm][k]) for nm in src.names if nm in params}
        swept_gains = {nm: _exact(vals[nm][k]) for nm in src.names if nm not in params}
        given_gains = {**fixed, **swept_gains} or None
        _agree(d.yaml, over, rows[k], given_gains)


def _system_files() -> list[Path]:
    return sorted(SYSTEMS.glob("*.yaml"))


@pytest.mark.parametrize("path", _system_files(), ids=lambda p: p.stem)
def test_sweep_correct_agrees_on_the_systems_files(path: Path) -> None:
    # Seeded random gains around the corrected bound (some below it, most above), and for
    # the Pendubot also X0, the parameter of the README's k x X0 grid.
    spec = load_spec(path)
    system = build_system(spec, {})
    cm = condition_matrices(system)
    a = analyse(system, cm, force=True, with_target=False)
    assert a is not None and a.result is not None
    rng = random.Random(f"sweep-correct:{path.stem}")
    names = list(cm.gains)
    ref = {g: max(_lower(a.lower().get(g)) or 1.0, 1.0) for g in names}
    count = 4
    vals = {g: np.array([_exact_float(rng.uniform(0.5, 3.0) * ref[g]) for _ in range(count)]) for g in names}
    if path.stem == "pendubot":
        vals["X0"] = np.array([float(rng.randint(26, 126)) for _ in range(count)])
    text = path.read_text()
    rows = _rows(text, list(vals), vals)
    for k in range(count):
        over = {"X0": _exact(vals["X0"][k])} if "X0" in vals else {}
        gains = {g: _exact(vals[g][k]) for g in names}
        _agree(path, over, rows[k], gains)


def _exact_float(x: float) -> float:
    """Round to 6 significant digits, so the CSV text and the exact rational agree."""
    return float(f"{x:.6g}")


def test_pendubot_corrected_row_by_hand() -> None:
    # docs/method.md, "The exactness correction", Pendubot: C = [1300/53, -2340/53],
    # k > 36855/53; at k = 2 * 36855/53 (Kv = 1) the corrected loop is hurwitz, max Re ~ -0.0979,
    # while the uncorrected gains violate (8) (k < 2444.46).
    k = 2 * 36855 / 53
    result = runner.invoke(
        app, ["sweep", str(SYSTEMS / "pendubot.yaml"), "--grid", f"k={k!r}:{k!r}:1", "--linearize",
              "--correct", "--format", "json"],
    )
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["corrected"] is True and doc["correction"] == "min-norm"
    (row,) = doc["rows"]
    assert row["corrected"] is True and row["skew_residual"] <= 1e-12
    assert math.isclose(row["C_1_1"], 1300 / 53, rel_tol=1e-12)
    assert math.isclose(row["C_1_2"], -2340 / 53, rel_tol=1e-12)
    assert math.isclose(row["bound_k"], 36855 / 53, rel_tol=1e-12)
    assert math.isclose(row["rho"], 560 / 81, rel_tol=1e-12)
    assert row["case"] == "A1"
    assert (row["verdict"], row["reason"]) == ("pass", "hurwitz")
    assert -0.0985 < row["max_re"] < -0.0975
    # eta_C is exact: no eta-not-exact warning; zeta_min = 0.030 (issue 19) is below 0.05: low-damping
    assert row["warnings"] == "low-damping"
    # Without --correct the same point fails: the uncorrected bound is 2444.46 > k.
    plain = runner.invoke(app, ["sweep", str(SYSTEMS / "pendubot.yaml"), "--grid", f"k={k!r}:{k!r}:1"])
    lines = [ln for ln in plain.stdout.splitlines() if ln and not ln.startswith("#")]
    head, first = lines[0].split(","), lines[1].split(",")
    got = dict(zip(head, first, strict=True))
    assert "corrected" not in got and "C_1_1" not in got
    assert (got["verdict"], got["reason"]) == ("fail", "gains-violate")


def test_a_symmetric_J_gets_C_zero_and_an_unchanged_row() -> None:
    # The cable robot's J is already symmetric (eta exact): C = 0, and every figure of the
    # corrected sweep equals the uncorrected one.
    args = [str(SYSTEMS / "cable_robot.yaml"), "--grid", "k1=1:20:3", "--linearize", "--format", "json"]
    plain = json.loads(runner.invoke(app, ["sweep", *args]).stdout)
    corr = json.loads(runner.invoke(app, ["sweep", *args, "--correct"]).stdout)
    for a, b in zip(plain["rows"], corr["rows"], strict=True):
        assert b["corrected"] is True
        assert all(b[f"C_{i}_{j}"] == 0.0 for i in (1, 2) for j in (1, 2, 3))
        for key, v in a.items():
            assert b[key] == v, key


NO_C = """\
name: no correction (n = 4, m = 2)
coordinates: [q1, q2, q3, q4]
parameters:
  s: 1
M: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
V: "s*(q2*q3 + q3**2 + q4**2)"
G: [[1, 0], [0, 1], [0, 0], [0, 0]]
Md: [[2, 0, 0, 0], [0, 2, 0, 1], [0, 0, 1, 0], [0, 1, 0, 1]]
invariants:
  - {expr: "q1", gain: k1}
  - {expr: "q2 - q4", gain: k2}
equilibrium: {q1: 0, q2: 0, q3: 0, q4: 0}
"""


def test_no_correction_point_keeps_the_uncorrected_figures_and_verdict() -> None:
    # n = 4, m = 2, M = I, G = [e1 e2], G_perp = [e3; e4]: Gamma = G_perp M_d = [[0, 0, 1, 0],
    # [0, 1, 0, 1]] annihilates grad q1 = e1 and grad (q2 - q4) = e2 - e4. At q_d,
    # Jg = G_perp Hess V = s [[0, 1, 2, 0], [0, 0, 0, 2]] and M_d G_perp^T = [[0, 0], [0, 1],
    # [1, 0], [0, 1]], so X = Jg M^-1 M_d G_perp^T = s [[2, 1], [0, 2]]: not symmetric, so no
    # C exists (docs/method.md, "The exactness correction") and the corrected law does not exist at any s.
    spec = parse_spec(NO_C, "<no-c>")
    system = build_system(spec, {})
    cm = condition_matrices(system)
    M, Md, Jg, Gp = (to_numpy(x) for x in (cm.M, cm.Md, cm.Jg, cm.G_perp))
    X = Jg @ np.linalg.inv(M) @ Md @ Gp.T
    np.testing.assert_allclose(X, [[2, 1], [0, 2]], atol=1e-12)
    vals = {"s": np.array([1.0, 2.0])}
    rows = _rows(NO_C, ["s"], vals)
    plain_model = sw.prepare(spec, ["s"], linearize=True, first_point={"s": 1.0})
    plain = wr.as_rows(sw.evaluate(plain_model, np.arange(2, dtype=np.int64), vals))
    for r, p in zip(rows, plain, strict=True):
        assert r["corrected"] is False and r["skew_residual"] > 0
        assert r["C_1_1"] is None
        # As check --correct: no corrected law exists here, so the paper's verdict stands.
        for key in ("verdict", "reason", "feasible", "bound_k1", "bound_k2", "eta_skew_norm"):
            assert r[key] == p[key], key


def _pendubot_with(tmp_path: Path, value: str) -> Path:
    out = tmp_path / "pendubot.yaml"
    out.write_text((SYSTEMS / "pendubot.yaml").read_text().rstrip("\n") + f"\ncorrection: {value}\n")
    return out


def _json_sweep(*args: str) -> tuple[int, dict[str, Any]]:
    result = runner.invoke(app, ["sweep", *args, "--format", "json"])
    return result.exit_code, json.loads(result.stdout) if result.stdout.strip() else {}


def test_the_file_key_min_norm_applies_without_the_flag(tmp_path: Path) -> None:
    path = _pendubot_with(tmp_path, "min-norm")
    code, doc = _json_sweep(str(path), "--grid", "k=1400:1400:1")
    assert code == 0 and doc["corrected"] is True and doc["correction"] == "min-norm"
    (row,) = doc["rows"]
    assert math.isclose(row["bound_k"], 36855 / 53, rel_tol=1e-12)
    assert math.isclose(row["C_1_1"], 1300 / 53, rel_tol=1e-12)


def test_the_file_key_explicit_c_is_judged_per_point(tmp_path: Path) -> None:
    # C = [104, 0] solves C1 = 9 C2/5 + 104 at g = 10 (docs/method.md; the bound is then
    # k > 55809/53). C scales with g, so at g = 20 this C leaves J_C non-symmetric: the
    # model check 'correction' fails there (as validate says at that g), at every point.
    path = _pendubot_with(tmp_path, "[[104, 0]]")
    code, doc = _json_sweep(str(path), "--grid", "g=10:20:2", "--gain", "k=2000", "--linearize",
                            "--spot-checks", "0")
    assert code == 0 and doc["correction"] == "given"
    at10, at20 = doc["rows"]
    assert at10["corrected"] is True and (at10["C_1_1"], at10["C_1_2"]) == (104.0, 0.0)
    assert math.isclose(at10["bound_k"], 55809 / 53, rel_tol=1e-12)
    assert at10["verdict"] == "pass"
    assert (at20["verdict"], at20["reason"], at20["failed_check"]) == ("fail", "model:correction", "correction")
    # Without a swept parameter the check is decided once: every point fails it (check
    # refuses the same file, a located exit 2 at the value: test_correction_wiring).
    bad = _pendubot_with(tmp_path, "[[100, 0]]")
    code, doc = _json_sweep(str(bad), "--grid", "k=1000:2000:2")
    assert code == 0
    assert [(r["verdict"], r["reason"]) for r in doc["rows"]] == [("fail", "model:correction")] * 2
