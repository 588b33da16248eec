"""Hostile and careless system files: limits, no wrong pass, located errors, outputs.

Each test is one class of failure: a file that used to hang, exhaust memory, pass
wrongly, end in an internal error (exit 4) or give an unlocated message.  The base
design (``BASE``) passes: M = M_d = [[2, 1], [1, 1]], V = c (1 - cos q1) with c = 3,
G = e2, so G_perp = [1, 0], z = q2 solves (6) and the linearization is hurwitz at the
probe (tests/data/coupled_stable.yaml).  Files that could hang run in a subprocess
whose timeout is a hang guard only.
"""

from __future__ import annotations

import csv
import importlib
import io
import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import sympy as sp
from typer.testing import CliRunner

from idapbc_cli.analysis import model_checks as checks
from idapbc_cli.analysis.check import CheckOptions, Verdict, check_system, load_system
from idapbc_cli.analysis.model_checks import Check, CheckStatus
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
PENDUBOT = ROOT / "systems" / "pendubot.yaml"
runner = CliRunner()
LOCATED = re.compile(r"^\S.*:\d+:\d+: \S")

BASE = """\
name: coupled
coordinates: [q1, q2]
parameters:
  c: 3
M: [[2, 1], [1, 1]]
V: "c*(1 - cos(q1))"
G: [[0], [1]]
Md: [[2, 1], [1, 1]]
invariants:
  - {expr: "q2", gain: k}
equilibrium: {q1: 0, q2: 0}
"""


def write(tmp: Path, text: str, name: str = "f.yaml") -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def variant(old: str, new: str, text: str = BASE) -> str:
    assert old in text
    return text.replace(old, new, 1)


def check_cli(path: Path, *extra: str) -> tuple[int, str, str]:
    """``idapbc check`` in a subprocess (exit code, stdout, stderr); the timeout is a hang guard."""
    r = subprocess.run(
        [sys.executable, "-c", "from idapbc_cli.cli import main; main()", "check", str(path), *extra],
        capture_output=True, text=True, timeout=120, cwd=ROOT, env=dict(os.environ, NO_COLOR="1"),
    )  # fmt: skip
    return r.returncode, r.stdout, r.stderr


def located_lines(stderr: str) -> list[str]:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert lines and all(LOCATED.match(ln) for ln in lines), stderr
    return lines


def test_base_design_passes(tmp_path: Path) -> None:
    assert runner.invoke(app, ["check", str(write(tmp_path, BASE))]).exit_code == 0


# ----------------------------------------------------------------------------- 1. limits


@pytest.mark.parametrize(
    ("params", "where", "message"),
    [
        # b = 2**(10**64): the exponent is the resolved value of a
        ('  a: "10**64"\n  b: "2**a"\n', "f.yaml:6:10:", "exponent 1e+64 is too large"),
        # five chained **64 levels: (10**64)**64 already has 13,600 bits
        ('  a1: "10**64"\n  a2: "a1**64"\n  a3: "a2**64"\n  a4: "a3**64"\n  a5: "a4**64"\n', "f.yaml:6:",
         "number out of range in 'a1**64'"),
        ('  a: "10**9"\n  b: "exp(a)"\n', "f.yaml:6:", "number out of range in 'exp(a)'"),
    ],
)  # fmt: skip
def test_parameter_values_obey_the_limits(tmp_path: Path, params: str, where: str, message: str) -> None:
    code, _, err = check_cli(write(tmp_path, variant("  c: 3\n", "  c: 3\n" + params)))
    lines = located_lines(err)
    assert code == 2 and lines[0].startswith(f"{tmp_path}/{where}") and message in lines[0], err


def test_exponentially_growing_parameters_are_refused(tmp_path: Path) -> None:
    # a_{i+1} = sin(a_i) cos(a_i): the tree of a_i doubles at every level
    params = "  a0: 2\n" + "".join(f'  a{i + 1}: "sin(a{i})*cos(a{i})"\n' for i in range(30))
    text = variant("  c: 3\n", "  c: 3\n" + params).replace('"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + a30*q1**2"')
    code, _, err = check_cli(write(tmp_path, text))
    lines = located_lines(err)
    assert code == 2 and "parameter 'a" in lines[0], err


def test_a_long_chain_of_parameters_resolves(tmp_path: Path) -> None:
    # 1,500 chained parameters (no recursion in the topological sort); c = a0 = ... = 3
    chain = "".join(f'  a{i}: "a{i + 1}"\n' for i in range(1500)) + "  a1500: 3\n"
    text = variant("  c: 3\n", '  c: "a0"\n' + chain)
    code, out, err = check_cli(write(tmp_path, text))
    assert code == 0, err
    assert "verdict: PASS" in out


@pytest.mark.parametrize(
    ("old", "new", "col"),
    [
        ('"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + sin(exp(10**9))*q2"', 27),
        ('"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + exp(10**64)*q2"', 23),
        ('"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + exp(exp(exp(exp(10))))*q2"', 31),
    ],
)
def test_huge_values_in_expressions_are_located(tmp_path: Path, old: str, new: str, col: int) -> None:
    code, _, err = check_cli(write(tmp_path, variant(old, new)))
    lines = located_lines(err)
    assert code == 2 and lines[0].startswith(f"{tmp_path / 'f.yaml'}:6:{col}:"), err
    assert "number out of range" in lines[0]


def test_expanding_a_huge_power_is_bounded(tmp_path: Path) -> None:
    # The PDE and symmetry checks used to expand (q1+q2+1)**64*(q1-q2+2)**64 without a
    # bound; its 4.6 million estimated terms are now refused before the call.  M is indefinite at q_d (M12 = 2**64 > sqrt(2)), so the answer is a fail.
    big = '"(q1+q2+1)**64*(q1-q2+2)**64"'
    text = variant("M: [[2, 1], [1, 1]]", f"M: [[2, {big}], [{big}, 1]]")
    code, out, err = check_cli(write(tmp_path, text))
    assert code == 1, err
    assert "M is not positive definite at q_d" in out


def test_aliased_rows_and_many_coordinates_are_refused(tmp_path: Path) -> None:
    rows = "\n".join(["  - *r"] * 999)
    text = variant("M: [[2, 1], [1, 1]]", "M:\n  - &r [2, 1]\n" + rows)
    code, _, err = check_cli(write(tmp_path, text))
    assert code == 2 and located_lines(err)[0].endswith("M: 1000 rows; the limit is 12"), err
    names = ", ".join(f"x{i}" for i in range(30000))
    code, _, err = check_cli(write(tmp_path, variant("coordinates: [q1, q2]", f"coordinates: [{names}]")))
    assert code == 2 and "coordinates: 30000 coordinates; the limit is 12" in located_lines(err)[0], err


# ----------------------------------------------------------------------------- 2. no wrong pass


def test_equilibrium_is_decided_on_the_unmatched_force_itself(tmp_path: Path) -> None:
    # G_perp grad V = pi at q_d; the 10**20 acts along G and must not hide it
    text = variant('"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + pi*q1 + 10**20*q2"')
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    assert r.exit_code == 1
    assert "q_d is not an assignable equilibrium: G_perp grad V = (3.14159) at q_d" in " ".join(r.stdout.split())


@pytest.mark.parametrize(
    ("term", "named"),
    [(" - 4*q1*abs(q1)", "Abs(q1)"), (" + abs(q1)", "Abs(q1)"), (" + (q1**2)**(3/4)", "Abs(q1)**(3/2)")],
)
def test_a_kink_at_q_d_fails_naming_the_term(tmp_path: Path, term: str, named: str) -> None:
    # sign(0) = 0 made q_d look like a smooth minimum (and (q1**2)**(3/4) gave exit 4)
    text = variant('"c*(1 - cos(q1))"', f'"c*(1 - cos(q1)){term}"')
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    out = " ".join(r.stdout.split())
    assert r.exit_code == 1, r.output
    assert f"V is not twice differentiable at q_d, so the linearization is undefined: V has the term {named}" in out


def test_a_kink_away_from_q_d_is_allowed(tmp_path: Path) -> None:
    text = variant('"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + abs(q1 - 5)"')
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    assert "not twice differentiable" not in r.stdout


@pytest.mark.parametrize("name", ["sin", "exp", "pi", "E", "I", "S", "N", "Q", "O", "lambda", "min"])
def test_names_that_collide_are_refused(tmp_path: Path, name: str) -> None:
    text = variant("coordinates: [q1, q2]", f"coordinates: [{name}, q2]")
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    assert r.exit_code == 2
    first = located_lines(r.stderr)[0]
    assert first.startswith(f"{tmp_path / 'f.yaml'}:2:15: coordinates: '{name}'"), first
    for where, new in (("  c: 3\n", f"  c: 3\n  {name}: 1\n"), ("gain: k", f"gain: {name}")):
        r = runner.invoke(app, ["check", str(write(tmp_path, variant(where, new)))])
        assert r.exit_code == 2 and "reserved" in located_lines(r.stderr)[0], r.stderr


def test_a_parameter_named_e_does_not_shadow_euler_in_generated_code(tmp_path: Path) -> None:
    # lambdify prints E as 'e'; every call dummifies its arguments
    fn = sp.lambdify([sp.Symbol("e")], sp.E + 0 * sp.Symbol("e"), modules="mpmath", dummify=True)
    assert abs(float(fn(0)) - 2.718281828459045) < 1e-12
    text = variant("  c: 3\n", "  c: 3\n  e: 100\n").replace('"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + 0*e"')
    assert runner.invoke(app, ["check", str(write(tmp_path, text))]).exit_code == 0


def test_fewer_usable_points_than_asked_is_undecided(tmp_path: Path) -> None:
    # sqrt(-q1**2) is real only at q1 = 0: one usable point used to settle (6) "numerically"
    s = load_system(write(tmp_path, BASE))
    grad = sp.Matrix([0, 1])
    res = checks._pde_check(s, "z", [sp.sqrt(-s.q[0] ** 2) + s.q[0] * 0], sp.eye(2), grad, 12)
    assert res.status is CheckStatus.UNDECIDED
    assert "could be evaluated at only 1 of 12 points" in res.detail


def test_a_complex_invariant_is_not_a_pass(tmp_path: Path) -> None:
    text = variant('expr: "q2"', 'expr: "q2 + sqrt(-q1**2)"')
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    # sympy writes sqrt(-q1**2) as I*Abs(q1): the constant I is refused where it is written
    assert r.exit_code == 2, r.output
    assert located_lines(r.stderr)[0].endswith("invariants[1].expr: the constant I is not real (with the parameter values)")


def test_check_never_passes_with_an_undecided_model_check(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = checks.run_checks

    def with_open_check(system: object, **kw: object) -> list[Check]:
        return [*real(system, **kw), Check("pde", CheckStatus.UNDECIDED, "left open")]  # type: ignore[arg-type]

    monkeypatch.setattr(importlib.import_module("idapbc_cli.analysis.check"), "run_checks", with_open_check)
    res = check_system(load_system(write(tmp_path, BASE)), CheckOptions())
    assert res.verdict is Verdict.INCONCLUSIVE and res.exit_code == 3
    assert res.reason.startswith("model check 'pde' is undecided (left open)")


# ----------------------------------------------------------------------------- 3. exceptions are the file's fault


def test_a_non_real_constant_is_located(tmp_path: Path) -> None:
    # sqrt(a**2 - 9/16) with a tiny a is imaginary (it was a ValueError inside sympy)
    text = variant("  c: 3\n", '  c: 3\n  a: "1/10**30"\n').replace(
        '"c*(1 - cos(q1))"', '"c*(1 - cos(q1)) + sqrt(a**2 - 9/16)*q1**2"'
    )
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    assert r.exit_code == 2
    assert "is not real (with the parameter values)" in located_lines(r.stderr)[0]


def test_a_huge_grid_is_refused_before_allocating() -> None:
    r = runner.invoke(app, ["sweep", str(PENDUBOT), "--grid", "k=1:2:1000000000000"])
    assert r.exit_code == 2 and r.stderr.startswith("--grid 'k=1:2:1000000000000': NUM = 1000000000000 points")
    r = runner.invoke(app, ["sweep", str(PENDUBOT), "--grid", "k=1:2:1000000", "--grid", "X0=1:2:1000000"])
    assert r.exit_code == 2 and "the product has 1e+12 points" in r.stderr


def test_simulate_into_a_missing_directory(tmp_path: Path) -> None:
    r = runner.invoke(app, ["simulate", str(write(tmp_path, BASE)), "--t", "0.1", "--csv", str(tmp_path / "no" / "x.csv")])
    assert r.exit_code == 2 and r.stderr.startswith(f"--csv {tmp_path / 'no' / 'x.csv'}: cannot write")


def test_a_value_with_a_tiny_imaginary_part_is_located(tmp_path: Path) -> None:
    # (q1 - 1)**(1/10**20) at q1 = 0 is exp(i pi 1e-20): real within REL_TOL for the model
    # checks, but the double-precision stages failed on the complex value (exit 4)
    text = variant("G: [[0], [1]]", 'G: [[0], ["(q1 - 1)**(1/10**20)"]]')
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    assert r.exit_code == 2, r.output
    assert located_lines(r.stderr) == [f"{tmp_path / 'f.yaml'}:7:11: G[2,1]: its value is not real (imaginary part 3.1e-20)"]
    text = variant("  c: 3\n", '  c: 3\n  b: "(-2)**(1/10**20)"\n')
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    assert r.exit_code == 2, r.output
    assert located_lines(r.stderr)[0].startswith(f"{tmp_path / 'f.yaml'}:5:6: parameter 'b'")
    assert "not real" in r.stderr


# ----------------------------------------------------------------------------- 4. located messages


def test_an_exactly_positive_definite_but_ill_conditioned_m(tmp_path: Path) -> None:
    text = variant("M: [[2, 1], [1, 1]]", 'M: [[1, 0], [0, "1/10**20"]]').replace(
        "Md: [[2, 1], [1, 1]]", 'Md: [[1, 0], [0, "1/10**20"]]'
    )
    r = runner.invoke(app, ["check", str(write(tmp_path, text))])
    assert r.exit_code == 2
    line = located_lines(r.stderr)[0]
    assert line.startswith(f"{tmp_path / 'f.yaml'}:5:1: M at q_d has condition number 1e+20"), line
    assert "singular" not in line


@pytest.mark.parametrize(
    ("gains", "message"),
    [
        ("{k: 0}", "f.yaml:12:12: gains 'k': 0 is not positive"),
        ("{k: 123456789012345678901234567890}", "f.yaml:12:12: gains 'k': 123456789012345678901234567890 is out of range"),
    ],
)
def test_file_gains_are_located(tmp_path: Path, gains: str, message: str) -> None:
    r = runner.invoke(app, ["check", str(write(tmp_path, BASE + f"gains: {gains}\n"))])
    assert r.exit_code == 2 and located_lines(r.stderr)[0].startswith(f"{tmp_path}/{message}"), r.stderr
    assert "RuntimeWarning" not in r.stderr


def test_gain_option_mistakes_name_the_option(tmp_path: Path) -> None:
    r = runner.invoke(app, ["check", str(write(tmp_path, BASE)), "--gain", "k=0"])
    assert r.exit_code == 2 and r.stderr.startswith("--gain k: gain k = 0: the gains k_i of V_dh (7) must be positive")


def test_nul_byte_at_its_place_and_missing_equilibrium(tmp_path: Path) -> None:
    r = runner.invoke(app, ["check", str(write(tmp_path, variant('cos(q1))"', 'cos(q1))"\x00')))])
    assert r.exit_code == 2
    assert located_lines(r.stderr) == [f"{tmp_path / 'f.yaml'}:6:21: invalid YAML: character '\\x00' is not allowed in YAML text"]
    r = runner.invoke(app, ["check", str(write(tmp_path, variant("equilibrium: {q1: 0, q2: 0}\n", "")))])
    assert r.exit_code == 2 and located_lines(r.stderr) == [f"{tmp_path / 'f.yaml'}:1:1: missing required key 'equilibrium'"]


def test_explicit_standard_tags_are_refused(tmp_path: Path) -> None:
    r = runner.invoke(app, ["check", str(write(tmp_path, variant("  c: 3", "  c: !!int 3")))])
    assert r.exit_code == 2
    assert located_lines(r.stderr) == [f"{tmp_path / 'f.yaml'}:4:6: explicit YAML tag '!!int' is not allowed in a system file"]


# ----------------------------------------------------------------------------- 5. outputs


def _sweep(tmp: Path, name: str, *extra: str, system: Path = PENDUBOT, grid: str = "k=1000:20000:5:log") -> Path:
    out = tmp / name
    r = runner.invoke(app, ["sweep", str(system), "--grid", grid, "--spot-checks", "1", "-o", str(out), *extra])
    assert r.exit_code == 0, r.stderr
    return out


def test_output_onto_a_fifo_through_a_symlink_writes_into_it(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    link = tmp_path / "link"
    link.symlink_to(fifo)
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    _sweep(tmp_path, "link")
    reader.join(timeout=60)
    assert fifo.is_fifo() and link.is_symlink()  # neither was replaced by a regular file
    assert got and got[0].splitlines()[1].startswith("index,k,")


def test_csv_identity_line_and_readability(tmp_path: Path) -> None:
    out = _sweep(tmp_path, "s.csv", "--shard", "1/2")
    first = out.read_text().splitlines()[0].split(" ")
    assert first[:2] == ["#", "idapbc.sweep/1"]
    fields = dict(f.split("=") for f in first[2:])
    import hashlib

    assert fields["system"] == hashlib.sha256(PENDUBOT.read_bytes()).hexdigest()
    assert (fields["shard"], fields["total"], fields["rows"]) == ("1/2", "5", "2")  # indices 1, 3
    rows = list(csv.DictReader(ln for ln in io.StringIO(out.read_text()) if not ln.startswith("#")))
    assert [r["index"] for r in rows] == ["1", "3"]
    pd = pytest.importorskip("pandas")
    assert list(pd.read_csv(out, comment="#")["index"]) == [1, 3]


@pytest.mark.parametrize("fmt", ["csv", "json"])
def test_merge_refuses_other_sweeps_missing_and_truncated_shards(tmp_path: Path, fmt: str) -> None:
    ext = f".{fmt}"
    s0, s1 = (_sweep(tmp_path, f"s{i}{ext}", "--format", fmt, "--shard", f"{i}/2") for i in range(2))
    r = runner.invoke(app, ["merge", str(s0), str(s1)])
    assert r.exit_code == 0, r.stderr
    # another grid
    g1 = _sweep(tmp_path, f"g1{ext}", "--format", fmt, "--shard", "1/2", grid="k=1000:30000:5:log")
    r = runner.invoke(app, ["merge", str(s0), str(g1)])
    assert r.exit_code == 2 and "is a shard of another sweep" in r.stderr and "grid" in r.stderr, r.stderr
    # another system file (the same design with another description)
    other = write(tmp_path, PENDUBOT.read_text().replace("name: pendubot", "name: pendubot\n# a copy"), "p2.yaml")
    o1 = _sweep(tmp_path, f"o1{ext}", "--format", fmt, "--shard", "1/2", system=other)
    r = runner.invoke(app, ["merge", str(s0), str(o1)])
    assert r.exit_code == 2 and "another system file" in r.stderr, r.stderr
    # a missing shard, also the last one (no gap in the indices shows it)
    r = runner.invoke(app, ["merge", str(s0)])
    assert r.exit_code == 2 and "the sweep has 2 shards; missing: 1/2" in r.stderr, r.stderr
    # a truncated shard
    text = s1.read_text()
    if fmt == "csv":
        cut = text.rsplit("\n", 3)[0] + "\n"  # the last row and the digest line are gone
    else:
        import json

        doc = json.loads(text)
        doc["rows"] = doc["rows"][:-1]
        cut = json.dumps(doc)
    t1 = write(tmp_path, cut, f"t1{ext}")
    r = runner.invoke(app, ["merge", str(s0), str(t1)])
    # (a csv file cut anywhere loses its digest line, its last line)
    truncated = "is truncated: 1 of its 2 rows" if fmt == "json" else "is truncated: it ends before its digest line"
    assert r.exit_code == 2 and truncated in r.stderr, r.stderr
    if fmt == "csv":
        body = text.rsplit("\n", 2)[0]  # without the digest line
        for cut in (body[:-20], text[:-20]):  # cut inside the last row; inside the digest line
            half = write(tmp_path, cut, f"h1{ext}")
            r = runner.invoke(app, ["merge", str(s0), str(half)])
            assert r.exit_code == 2 and "truncated" in r.stderr, r.stderr


def test_a_check_that_runs_out_of_time_is_inconclusive(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import time

    def slow(*args: object, **kw: object) -> object:
        time.sleep(30)  # stands for a symbolic step that takes too long
        raise AssertionError("not interrupted")

    # The job runs in a forked worker, which inherits the patched function; the parent
    # kills it at the deadline and says which step it was in.
    monkeypatch.setattr(importlib.import_module("idapbc_cli.analysis.check"), "check_system", slow)
    f = write(tmp_path, BASE)
    r = runner.invoke(app, ["check", str(f), "--deadline", "0.5"])
    assert r.exit_code == 3, r.output
    assert "the deadline of 0.5 s ran out during" in " ".join(r.stdout.split())
    assert r.stderr.startswith(f"{f}: inconclusive: the deadline of 0.5 s ran out during "), r.stderr
    monkeypatch.setattr("idapbc_cli.analysis.model_checks.run_checks", slow)
    r = runner.invoke(app, ["validate", str(f), "--deadline", "0.5"])
    assert r.exit_code == 3 and "deadline" in r.stdout, r.output
