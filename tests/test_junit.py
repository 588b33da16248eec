"""Tests of ``--junit FILE`` (idapbc_cli.output.junit), read back with junitparser.

Expected figures come from elsewhere than the renderer:

* the reasons and the verdicts from ``check --json`` / ``validate --json`` of the
  same files, and the ``FILE:LINE:COL`` lines from stderr;
* the cable robot (the paper's IV.A, systems/cable_robot.yaml): beta = diag(0, 0, -m g / y_d),
  so condition (8) is feasible iff y_d < 0; the points of ``y_d=-1.75:2.25:9``
  that fall short of ``--require feasible`` are those with y_d > 0;
* the Pendubot fails at every k (its third Hurwitz determinant is negative for
  every k, README), so ``--require pass`` is short at every point.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from junitparser import Error, Failure, JUnitXml, Skipped, TestCase
from typer.testing import CliRunner

from idapbc_cli.cli import app
from idapbc_cli.output.junit import Case, Suite, render
from idapbc_cli.sweeps.writers import SHOWN_FAILURES

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
DATA = Path(__file__).parent / "data"
GOLDEN = Path(__file__).parent / "golden"


def run(*args: object) -> tuple[int, str, str]:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


def cases(path: Path) -> list[TestCase]:
    xml = JUnitXml.fromfile(str(path))
    suites = list(xml)
    assert len(suites) == 1
    suite = suites[0]
    listed = list(suite)
    # the counts in the attributes are those of the cases
    assert suite.tests == len(listed)
    assert suite.failures == sum(isinstance(r, Failure) for c in listed for r in c.result)
    assert suite.errors == sum(isinstance(r, Error) for c in listed for r in c.result)
    assert suite.skipped == sum(isinstance(r, Skipped) for c in listed for r in c.result)
    return listed


def outcome(case: TestCase) -> str:
    if not case.result:
        return "pass"
    (r,) = case.result
    return {Failure: "failure", Error: "error", Skipped: "skipped"}[type(r)]


def write_bad(tmp_path: Path) -> Path:
    bad = tmp_path / "bad.yaml"
    bad.write_text((GOLDEN / "bad.yaml").read_text())
    return bad


# ----------------------------------------------------------------------------- check


def test_check_one_case_per_file(tmp_path: Path) -> None:
    bad = write_bad(tmp_path)
    files = [SYSTEMS / "pendubot.yaml", SYSTEMS / "cable_robot.yaml", bad]
    out = tmp_path / "check.xml"
    code, _, err = run("check", *files, "--junit", out)
    assert code == 2
    _, js, _ = run("check", *files, "--json")
    docs = json.loads(js)
    got = cases(out)
    assert [c.name for c in got] == [str(f) for f in files]
    assert all(c.classname == "idapbc.check" for c in got)
    assert [outcome(c) for c in got] == ["failure", "pass", "error"]
    fail = got[0].result[0]
    assert fail.message == docs[0]["reason"] and fail.type == "fail"
    assert "verdict fail (exit code 1)" in fail.text
    assert "warning eta-not-exact:" in fail.text
    # the error carries the FILE:LINE:COL lines printed on stderr
    error = got[2].result[0]
    located = [line for line in err.splitlines() if line.startswith(str(bad))]
    assert located and error.message == located[0] and error.text == "\n".join(located)
    assert re.match(rf"{re.escape(str(bad))}:4:5: ", error.message)
    assert "verdict pass" in got[1].system_out


def test_check_inconclusive_is_skipped(tmp_path: Path) -> None:
    out = tmp_path / "check.xml"
    code, _, _ = run("check", SYSTEMS / "pendubot.yaml", "--set", "a1=null", "--junit", out)
    assert code == 3
    _, js, _ = run("check", SYSTEMS / "pendubot.yaml", "--set", "a1=null", "--json")
    (case,) = cases(out)
    assert outcome(case) == "skipped"
    assert case.result[0].message == "inconclusive: " + json.loads(js)["reason"]


def test_check_junit_golden(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    out = tmp_path / "check.xml"
    run("check", "systems/pendubot.yaml", "systems/cable_robot.yaml", "tests/golden/bad.yaml", "--junit", out)
    assert out.read_text() == (GOLDEN / "check.junit.xml").read_text()


def test_junit_file_that_cannot_be_written(tmp_path: Path) -> None:
    code, _, err = run("check", SYSTEMS / "cable_robot.yaml", "--junit", tmp_path / "no" / "such" / "dir.xml")
    assert code == 2
    assert "Traceback" not in err
    # the message names the option the user gave, not -o
    assert err.strip().splitlines()[-1] == f"--junit {tmp_path / 'no' / 'such' / 'dir.xml'}: cannot write in {tmp_path / 'no' / 'such'}: No such file or directory"


# ----------------------------------------------------------------------------- validate


def test_validate_one_case_per_file(tmp_path: Path) -> None:
    undecided = tmp_path / "undecided.yaml"
    undecided.write_text((DATA / "toy.yaml").read_text().replace("  a: 2\n", "  a: null\n", 1))
    files = [DATA / "toy.yaml", DATA / "checks" / "M_pd_bad.yaml", undecided, DATA / "several_mistakes.yaml"]
    out = tmp_path / "validate.xml"
    code, _, err = run("validate", *files, "--junit", out)
    assert code == 2
    _, js, _ = run("validate", *files, "--json")
    docs = json.loads(js)
    got = cases(out)
    assert [c.name for c in got] == [str(f) for f in files]
    assert [outcome(c) for c in got] == ["pass", "failure", "skipped", "error"]
    failed = [c for c in docs[1]["checks"] if c["status"] == "fail"]
    assert failed and got[1].result[0].message == "; ".join(f"{c['id']}: {c['detail']}" for c in failed)
    assert got[1].result[0].type == "model-check"
    undecided_checks = [c for c in docs[2]["checks"] if c["status"] == "undecided"]
    assert undecided_checks
    assert got[2].result[0].message == "undecided: " + "; ".join(f"{c['id']}: {c['detail']}" for c in undecided_checks)
    # every located problem of the invalid file, as on stderr and in the JSON
    problems = docs[3]["errors"]
    assert len(problems) > 1
    lines = [f"{p['file']}:{p['line']}:{p['col']}: {p['message']}" for p in problems]
    assert got[3].result[0].text == "\n".join(lines)
    assert all(line in err for line in lines)


# ----------------------------------------------------------------------------- sweep


CABLE_Y = np.linspace(-1.75, 2.25, 9)  # the grid y_d=-1.75:2.25:9


def test_sweep_require_feasible_lists_the_infeasible_points(tmp_path: Path) -> None:
    # cable robot (IV.A): beta = diag(0, 0, -m g / y_d), so (8) is feasible iff y_d < 0.
    out = tmp_path / "sweep.xml"
    code, _, _ = run("sweep", SYSTEMS / "cable_robot.yaml", "--grid", "y_d=-1.75:2.25:9", "--require", "feasible",
                     "--junit", out, "-o", tmp_path / "s.csv")  # fmt: skip
    assert code == 1
    short = [i for i, y in enumerate(CABLE_Y) if y > 0]
    assert short == [4, 5, 6, 7, 8]
    got = cases(out)
    assert [c.name for c in got] == [f"point {i}" for i in short] + ["summary"]
    assert all(outcome(c) == "failure" for c in got)
    assert all(c.classname == "idapbc.sweep" for c in got)
    (suite,) = list(JUnitXml.fromfile(str(out)))
    assert suite.name == f"idapbc sweep {SYSTEMS / 'cable_robot.yaml'}"
    for i, c in zip(short, got, strict=False):
        msg = c.result[0].message
        assert msg == f"point {i} (y_d = {CABLE_Y[i]:.6g}): fail (infeasible; not feasible)", msg
        assert c.result[0].type == "require-feasible"
    assert got[-1].result[0].message == f"--require feasible: {len(short)} of 9 point(s) fall short"


def test_sweep_require_pass_stops_listing_at_the_limit(tmp_path: Path) -> None:
    out = tmp_path / "sweep.xml"
    code, _, _ = run("sweep", SYSTEMS / "pendubot.yaml", "--grid", "k=100:1e5:30:log", "--linearize",
                     "--require", "pass", "--junit", out, "-o", tmp_path / "s.csv")  # fmt: skip
    assert code == 1
    got = cases(out)
    assert len(got) == SHOWN_FAILURES + 1
    assert [c.name for c in got[:-1]] == [f"point {i}" for i in range(SHOWN_FAILURES)]
    assert got[-1].name == "summary"
    assert got[-1].result[0].message == (
        f"--require pass: 30 of 30 point(s) fall short; the first {SHOWN_FAILURES} are listed as test cases"
    )
    assert "30 points: 0 pass, 30 fail" in got[-1].result[0].text


def test_sweep_shard_counts_its_own_points(tmp_path: Path) -> None:
    out = tmp_path / "sweep.xml"
    run("sweep", SYSTEMS / "cable_robot.yaml", "--grid", "y_d=-1.75:2.25:9", "--require", "feasible",
        "--shard", "1/3", "--junit", out, "-o", tmp_path / "s.csv")  # fmt: skip
    short = [i for i, y in enumerate(CABLE_Y) if y > 0 and i % 3 == 1]
    assert short == [4, 7]
    got = cases(out)
    assert [c.name for c in got] == [f"point {i}" for i in short] + ["summary"]
    assert got[-1].result[0].message == "--require feasible: 2 of 3 point(s) fall short"


def test_sweep_that_meets_the_requirement_has_one_passing_case(tmp_path: Path) -> None:
    out = tmp_path / "sweep.xml"
    code, _, _ = run("sweep", SYSTEMS / "cable_robot.yaml", "--grid", "k1=1:10:3", "--grid", "k2=1:10:3",
                     "--linearize", "--require", "pass", "--junit", out, "-o", tmp_path / "s.csv")  # fmt: skip
    assert code == 0
    (case,) = cases(out)
    assert case.name == "summary" and outcome(case) == "pass"
    assert case.system_out.startswith("--require pass: all 9 point(s) meet it")


def test_sweep_without_require(tmp_path: Path) -> None:
    out = tmp_path / "sweep.xml"
    code, _, _ = run("sweep", SYSTEMS / "pendubot.yaml", "--grid", "k=100:1e5:5:log", "--junit", out,
                     "-o", tmp_path / "s.csv")  # fmt: skip
    assert code == 0
    (case,) = cases(out)
    assert outcome(case) == "pass" and "no --require" in case.system_out


def test_sweep_invalid_input_is_an_error_case(tmp_path: Path) -> None:
    out = tmp_path / "sweep.xml"
    code, _, err = run("sweep", SYSTEMS / "pendubot.yaml", "--grid", "k=0:10:5:log", "--junit", out)
    assert code == 2
    (case,) = cases(out)
    assert outcome(case) == "error"
    assert case.result[0].message == err.strip().splitlines()[0]


# ----------------------------------------------------------------------------- the renderer


def test_render_escapes_and_drops_what_xml_cannot_carry(tmp_path: Path) -> None:
    text = render(Suite("s", (Case("c", "a <b> & \"c\"", "failure", "bad\x01 <msg> &", "t", "body\x0b]]>"),)))
    path = tmp_path / "x.xml"
    path.write_text(text)
    (case,) = cases(path)
    assert case.name == 'a <b> & "c"'
    assert case.result[0].message == "bad <msg> &"
    assert case.result[0].text == "body]]>"


def test_render_is_deterministic() -> None:
    suite = Suite("s", (Case("c", "one"), Case("c", "two", "skipped", "why")))
    assert render(suite) == render(suite)
    assert "time=" not in render(suite) and "timestamp" not in render(suite)
