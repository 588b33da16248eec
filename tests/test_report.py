"""Tests of ``idapbc report`` (idapbc_cli.output.report).

Golden files pin the whole markdown text of :func:`render_report` for the
fixture systems in tests/golden/ (snapshots of systems/pendubot.yaml and
systems/cable_robot.yaml, plus an invalid file).  To regenerate them after an
intended change of the report or of ``check``'s wording, run

    IDAPBC_REGEN_GOLDEN=1 .venv/bin/pytest tests/test_report.py

and review the diff of tests/golden/*.md.  The other tests check figures
derived independently: the paper's Pendubot (alpha, beta, rho = 560/81,
k > 16900*81/560 = 68445/28, case A1) and cable robot (beta = diag(0, 0, -m g/y_d),
any k1, k2 > 0), as docs/method.md states them.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from golden_noise import hand_solver_patch, quiet
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
from idapbc_cli.cli import app
from idapbc_cli.output.report import (
    ReportEntry,
    ReportOptions,
    corrected_min_eig_curve,
    make_report,
    min_eig_curve,
    plots_available,
    render_report,
    report_correction,
)

GOLDEN = Path(__file__).resolve().parent / "golden"
REGEN = os.environ.get("IDAPBC_REGEN_GOLDEN") == "1"
IMAGES = {
    "pendubot.yaml": {
        "min_eig": "report-1-pendubot-min-eig.png",
        "simulation": "report-1-pendubot-simulation.png",
        "correction_min_eig": "report-1-pendubot-correction-min-eig.png",
        "correction_simulation": "report-1-pendubot-correction-simulation.png",
    },
}


@pytest.fixture(scope="module")
def entries() -> Iterator[dict[str, ReportEntry]]:
    """Check results of the fixtures, with paths relative to tests/golden (as a user would type them)."""
    old = os.getcwd()
    os.chdir(GOLDEN)
    try:
        out = {}
        # No solver digits or float-noise residuals in the golden files (see golden_noise.py).
        with hand_solver_patch():
            for name in ("pendubot.yaml", "cable_robot.yaml"):
                system = load_system(name)
                result = quiet(check_system(system, CheckOptions()))
                out[name] = ReportEntry(name, system, result, correction=report_correction(system, result))
        yield out
    finally:
        os.chdir(old)


def _golden(name: str, text: str) -> None:
    path = GOLDEN / name
    if REGEN:
        path.write_text(text, encoding="utf-8")
        return
    assert path.exists(), f"missing golden file {path}; regenerate with IDAPBC_REGEN_GOLDEN=1"
    expected = path.read_text(encoding="utf-8")
    assert text == expected, f"{name} differs from the golden file; if intended, regenerate with IDAPBC_REGEN_GOLDEN=1"


def test_golden_pendubot(entries: dict[str, ReportEntry]) -> None:
    text = render_report([entries["pendubot.yaml"]], images=IMAGES)
    _golden("pendubot.md", text)


def test_golden_several_files(entries: dict[str, ReportEntry]) -> None:
    bad = ReportEntry("bad.yaml", None, None, "bad.yaml:4:4: V: unexpected end of the expression")
    text = render_report([entries["pendubot.yaml"], entries["cable_robot.yaml"], bad], images={})
    _golden("several.md", text)


def test_render_is_pure_and_deterministic(entries: dict[str, ReportEntry]) -> None:
    items = [entries["pendubot.yaml"], entries["cable_robot.yaml"]]
    a = render_report(items, images=IMAGES)
    b = render_report(list(reversed(items))[::-1], images=dict(IMAGES))
    assert a == b
    assert not re.search(r"\d{4}-\d{2}-\d{2}|\d{2}:\d{2}:\d{2}", a)  # no dates or times
    assert render_report(items, images={}).count("![") == 0


def test_pendubot_report_has_the_papers_figures(entries: dict[str, ReportEntry]) -> None:
    text = render_report([entries["pendubot.yaml"]], images=IMAGES)
    section = text.split("### Condition (8)")[1].split("###")[0]
    # alpha = [[1, 5/9], [5/9, 25/81]], beta = [[-550, -420], [-420, -290]] (IV.C)
    assert r"\alpha_{k} = \left[\begin{matrix}1 & \frac{5}{9}\\\frac{5}{9} & \frac{25}{81}\end{matrix}\right]" in section
    assert r"\beta = \left[\begin{matrix}-550 & -420\\-420 & -290\end{matrix}\right]" in section
    assert "case (14): **A1**" in section
    assert "rho = 560/81 ≈ 6.91358" in section
    assert "| $k$ | k > 2444.46 | 68445/28 |" in section
    # the system in LaTeX: M(q) of model (16), M_d^-1 given, one invariant with gain k
    assert r"$$M(q) = \left[\begin{matrix}c_{1} + c_{2} + 2 c_{3} \cos{\left(q_{2} \right)}" in text
    assert "$$M_d^{-1}(q) = " in text and r"(\text{gain } k)$$" in text
    assert text.count("$$") % 2 == 0
    # the linearization decides (docs/method.md: unstable just above the bound), and the plots are linked
    assert "### Linearized closed loop" in text and "Eigenvalues: " in text
    assert "](report-1-pendubot-min-eig.png)" in text and "](report-1-pendubot-simulation.png)" in text
    assert "**FAIL** (exit code 1)" in text


def test_cable_robot_report(entries: dict[str, ReportEntry]) -> None:
    text = render_report([entries["cable_robot.yaml"]], images={})
    # beta = diag(0, 0, -m g / y_d) = diag(0, 0, 981/100) with m = 1, y_d = -1 (IV.A)
    assert r"\beta = \left[\begin{matrix}0 & 0 & 0\\0 & 0 & 0\\0 & 0 & \frac{981}{100}\end{matrix}\right]" in text
    assert "| $k_{1}$ | k1 > 0 |" in text and "| $k_{2}$ | k2 > 0 |" in text
    assert "### LMI" in text and "**feasible**" in text
    assert "skew part of J: $|S| = |(J - J^T)/2|_F$ = 0" in text


def test_min_eig_curve_crosses_zero_at_the_bound(entries: dict[str, ReportEntry]) -> None:
    c = min_eig_curve(entries["pendubot.yaml"].result)  # type: ignore[arg-type]
    assert c is not None and c.bound is not None
    assert abs(c.bound - 68445 / 28) < 1e-9 * 68445 / 28
    below, above = c.y[c.x < c.bound * 0.999], c.y[c.x > c.bound * 1.001]
    assert np.all(below < 0) and np.all(above > 0)
    cable = min_eig_curve(entries["cable_robot.yaml"].result)  # type: ignore[arg-type]
    assert cable is not None and cable.bound == 0.0 and np.all(cable.y > 0)  # any k1, k2 > 0


def test_corrected_min_eig_curves_cross_zero_at_both_bounds(entries: dict[str, ReportEntry]) -> None:
    e = entries["pendubot.yaml"]
    assert e.result is not None and e.correction is not None
    curves = corrected_min_eig_curve(e.result, e.correction)
    assert curves is not None
    paper, corr = curves
    # paper: k > 68445/28; corrected (docs/method.md, "The exactness correction"): k > 36855/53
    for c, bound in ((paper, 68445 / 28), (corr, 36855 / 53)):
        assert c.bound is not None and abs(c.bound - bound) < 1e-9 * bound
        assert np.all(c.y[c.x < bound * 0.999] < 0) and np.all(c.y[c.x > bound * 1.001] > 0)
    assert np.array_equal(paper.x, corr.x)


@pytest.mark.skipif(not plots_available(), reason="matplotlib (the plot extra) is not installed")
def test_make_report_saves_linked_pngs(tmp_path: Path) -> None:
    out = tmp_path / "review.md"
    built = make_report([GOLDEN / "pendubot.yaml"], out, ReportOptions(t_sim=1.0))
    names = sorted(p.name for p in built.images)
    assert names == [
        "review-1-pendubot-correction-min-eig.png",
        "review-1-pendubot-correction-simulation.png",
        "review-1-pendubot-min-eig.png",
        "review-1-pendubot-simulation.png",
    ]
    for p in built.images:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"]({p.name})" in built.text
    assert built.exit_codes == [1]


def test_cli_report(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "r.md"
    r = runner.invoke(app, ["report", str(GOLDEN / "cable_robot.yaml"), str(GOLDEN / "bad.yaml"), "-o", str(out), "--no-plots"])
    assert r.exit_code == 2  # the worst of pass (cable robot) and invalid input (bad.yaml)
    text = out.read_text()
    assert "## 2. `" in text and "could not be checked" in text and "bad.yaml:4:" in text
    assert "bad.yaml:4:" in r.stderr and f"wrote {out}" in r.stderr
    assert sorted(os.listdir(tmp_path)) == ["r.md"]  # no plots asked, no temporary file left
    r = runner.invoke(app, ["report", str(GOLDEN / "cable_robot.yaml")])
    assert r.exit_code == 0 and r.stdout.startswith("# idapbc report\n")
