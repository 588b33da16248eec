"""Tests of reports made for where CI shows them: ``<details>`` blocks and ``report --github``.

``--github`` appends to the file GitHub Actions names in GITHUB_STEP_SUMMARY; the
expected text is what ``report FILE --no-plots`` prints on stdout, a path that
does not go through the append.  The golden files of tests/test_report.py pin
the whole text, ``<details>`` included.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from idapbc_cli.cli import app
from idapbc_cli.output.report import STEP_SUMMARY_LIMIT, append_step_summary, step_summary_path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = Path(__file__).parent / "golden"
DATA = Path(__file__).parent / "data"
CABLE = GOLDEN / "cable_robot.yaml"


def run(*args: object, env: dict[str, str] | None = None) -> tuple[int, str, str]:
    r = CliRunner().invoke(app, [str(a) for a in args], env=env)
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


def outside_details(text: str) -> str:
    return re.sub(r"<details>.*?</details>\n", "", text, flags=re.S)


# ----------------------------------------------------------------------------- <details>


def test_long_sections_are_collapsed() -> None:
    text = (GOLDEN / "pendubot.md").read_text()
    # system, model checks, eigenvalues, and the corrected design's details
    assert text.count("<details>") == text.count("</details>") == 4
    # each block: <summary> on the next line, then a blank line (GitHub renders markdown only after it)
    for m in re.finditer(r"<details>\n(.*)\n(.*)\n", text):
        assert re.fullmatch(r"<summary>[^<>]+</summary>", m.group(1)) and m.group(2) == ""
    visible = outside_details(text)
    assert "| `kinetic_pde` |" not in visible and "Eigenvalues:" not in visible and "$$M(q)" not in visible
    # what a reviewer needs stays visible: the summary table, condition (8), bounds and the verdict
    for kept in ("| 1 | pendubot |", "### Condition (8)", "68445/28", "**unstable**", "**FAIL** (exit code 1)"):
        assert kept in visible, kept
    assert "<summary>10 check(s): 10 pass</summary>" in text
    assert "<summary>4 eigenvalues</summary>" in text


def test_failed_checks_are_named_in_the_summary_line(tmp_path: Path) -> None:
    code, out, _ = run("report", DATA / "checks" / "M_pd_bad.yaml", "--no-plots")
    assert code == 1
    (line,) = [s for s in out.splitlines() if s.startswith("<summary>") and "check(s)" in s]
    assert re.fullmatch(r"<summary>\d+ check\(s\): 1 fail, .*\(failed: M_pd\)</summary>", line), line


# ----------------------------------------------------------------------------- --github


def test_github_appends_to_the_step_summary(tmp_path: Path) -> None:
    summary = tmp_path / "step_summary.md"
    summary.write_text("## earlier step\n")
    _, expected, _ = run("report", CABLE, "--no-plots")
    code, out, err = run("report", CABLE, "--github", env={"GITHUB_STEP_SUMMARY": str(summary)})
    assert code == 0 and out == ""
    assert summary.read_text() == "## earlier step\n" + expected
    assert f"appended the report to the job summary ({summary})" in err
    run("report", CABLE, "--github", env={"GITHUB_STEP_SUMMARY": str(summary)})
    assert summary.read_text() == "## earlier step\n" + expected + expected


def test_github_with_output_writes_both_and_no_images_in_the_summary(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    summary = tmp_path / "step_summary.md"
    out = tmp_path / "report.md"
    code, stdout, _ = run("report", GOLDEN / "pendubot.yaml", "--github", "-o", out, "--t", "1",
                          env={"GITHUB_STEP_SUMMARY": str(summary)})  # fmt: skip
    assert code == 1 and stdout == ""
    assert "](report-1-pendubot-min-eig.png)" in out.read_text()
    assert "![" not in summary.read_text()  # relative links cannot be reached from the summary page
    assert summary.read_text() == out.read_text().split("### Plots")[0].rstrip("\n") + "\n"


def test_github_without_the_variable_writes_stdout_with_a_note() -> None:
    _, expected, _ = run("report", CABLE, "--no-plots")
    code, out, err = run("report", CABLE, "--github", env={"GITHUB_STEP_SUMMARY": ""})
    assert code == 0 and out == expected
    assert "--github: GITHUB_STEP_SUMMARY is not set" in err


def test_github_summary_that_cannot_be_opened(tmp_path: Path) -> None:
    code, out, err = run("report", CABLE, "--github", env={"GITHUB_STEP_SUMMARY": str(tmp_path)})  # a directory
    assert code == 2 and out == ""
    assert err.startswith(f"--github: cannot append to GITHUB_STEP_SUMMARY={tmp_path}: ")
    assert "Traceback" not in err


def test_step_summary_helpers(tmp_path: Path) -> None:
    assert step_summary_path({}) is None and step_summary_path({"GITHUB_STEP_SUMMARY": ""}) is None
    assert step_summary_path({"GITHUB_STEP_SUMMARY": "/x/y"}) == Path("/x/y")
    path = tmp_path / "s.md"
    assert append_step_summary(path, "a") is None
    assert path.read_text() == "a\n"
    note = append_step_summary(path, "x" * (STEP_SUMMARY_LIMIT + 1))
    assert note is not None and str(STEP_SUMMARY_LIMIT) in note
