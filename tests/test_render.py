"""Golden files for the renderers of `check` and `classify` (pure functions of results).

Regenerate after an intended wording change with
    IDAPBC_REGEN_GOLDEN=1 .venv/bin/pytest tests/test_render.py
and review the diff of tests/golden/check_*.txt / *.json.
The figures inside the golden files are the ones the other tests derive
independently (rho = 560/81, k > 68445/28, the cable robot's beta).

Nothing solver- or rounding-dependent is pinned: the LMI is solved by a stand-in for
Clarabel that returns the optimum derived by hand (the real solver is compared with that
optimum separately), the PDE residuals that are float noise (about 1e-31 at 30 digits)
are checked to be below 1e-25 and shown as "< 1e-25", and JSON floats are compared to
12 significant digits. The renderers themselves are unchanged.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from idapbc_cli import lmi
from idapbc_cli.check import CheckResult, run_check
from idapbc_cli.cli import app
from idapbc_cli.render import check_dict, check_text, to_json

GOLDEN = Path(__file__).resolve().parent / "golden"
REGEN = os.environ.get("IDAPBC_REGEN_GOLDEN") == "1"
runner = CliRunner()


def _golden(name: str, text: str) -> None:
    path = GOLDEN / name
    if REGEN:
        path.write_text(text)
    assert path.exists(), f"{path} missing: run with IDAPBC_REGEN_GOLDEN=1"
    assert text == path.read_text()


# Scaled cable-robot LMI (lmi.py divides alpha_i by |alpha_i| and everything by
# s = |beta| = 9.81): C = diag(g1, g2, 1) >= (eps/s) I with eps/s = 1e-6, so the least
# gains are g1 = g2 = 1e-6, i.e. k1 = 9.81e-6 and k2 = 9.81e-6/4 = 2.4525e-6.
CABLE_SCALED_OPTIMUM = 1e-6
CABLE_OPTIMUM = (9.81e-6, 9.81e-6 / 4)


def _hand_solver(problem: Any, solver: str) -> str:
    """Stand-in for Clarabel on the cable robot's min-gain LMI: the optimum derived by hand."""
    (g,) = [v for v in problem.variables() if v.name() == "g"]
    g.value = np.full(g.shape, CABLE_SCALED_OPTIMUM)
    return "optimal"


RESIDUAL = re.compile(r"(max relative residual )(\d(?:\.\d+)?e-\d+)")


def _quiet(r: CheckResult) -> CheckResult:
    """The result with its float-noise PDE residuals (checked < 1e-25) shown as "< 1e-25"."""
    checks = []
    for c in r.checks:
        m = RESIDUAL.search(c.detail)
        if m:
            assert float(m.group(2)) < 1e-25, c.detail
            c = replace(c, detail=RESIDUAL.sub(r"\g<1>< 1e-25", c.detail))
        checks.append(c)
    return replace(r, checks=tuple(checks))


def _round(x: Any) -> Any:
    """Floats to 12 significant digits, recursively (e.g. -0.5000000000000001 -> -0.5)."""
    if isinstance(x, float):
        return float(f"{x:.12g}")
    if isinstance(x, list):
        return [_round(v) for v in x]
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    return x


@pytest.fixture
def hand_solver(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lmi, "_call_solver", _hand_solver)


@pytest.mark.parametrize("stem", ["pendubot", "cable_robot"])
def test_check_text_golden(stem: str, hand_solver: None) -> None:
    r = _quiet(run_check(GOLDEN / f"{stem}.yaml"))
    _golden(f"check_{stem}.txt", check_text(r, color=False, width=100).replace(str(GOLDEN), "GOLDEN"))


@pytest.mark.parametrize("stem", ["pendubot", "cable_robot"])
def test_check_json_golden(stem: str, hand_solver: None) -> None:
    r = _quiet(run_check(GOLDEN / f"{stem}.yaml"))
    doc = _round(check_dict(r))
    doc["file"] = Path(doc["file"]).name
    _golden(f"check_{stem}.json", to_json(doc) + "\n")


def test_clarabel_finds_the_hand_optimum_of_the_cable_robot_lmi() -> None:
    # What the stand-in replaces: the real solver's least gains agree with the hand optimum
    # (to the solver's accuracy; an interior-point answer lies slightly inside), and they
    # are verified: C(k) = diag(k1, 4 k2, 9.81) > 0.
    r = run_check(GOLDEN / "cable_robot.yaml")
    assert r.lmi is not None and r.lmi.outcome.value == "feasible" and r.lmi.solver == "CLARABEL"
    assert r.lmi.gains is not None
    assert list(r.lmi.gains) == pytest.approx(list(CABLE_OPTIMUM), rel=1e-3)
    assert r.lmi.min_eig_verified == pytest.approx(min(r.lmi.gains[0], 4 * r.lmi.gains[1]), rel=1e-9)


def test_text_is_plain_without_a_terminal() -> None:
    r = run_check(GOLDEN / "pendubot.yaml")
    assert "\x1b[" not in check_text(r, color=False)
    assert "\x1b[" in check_text(r, color=True)


def test_classify_cli_prints_paper_figures() -> None:
    result = runner.invoke(app, ["classify", "--alpha", "[[1, 5/9], [5/9, 25/81]]", "--beta", "[[-550, -420], [-420, -290]]"])
    assert result.exit_code == 0
    assert "case A1" in result.stdout
    assert "rho = 560/81 ≈ 6.9136" in result.stdout
    assert "k > 2444.46" in result.stdout
    doc = json.loads(runner.invoke(app, ["classify", "--alpha", "[[1, 5/9], [5/9, 25/81]]", "--beta", "[[-550, -420], [-420, -290]]", "--json"]).stdout)
    assert doc["case"] == "A1" and doc["rho_exact"] == "560/81" and doc["bound"]["exact"] == "68445/28"


@pytest.mark.parametrize(
    ("alpha", "beta", "cases", "code"),
    [
        ("[[1, 1], [1, 1]]", "[[-1, -1], [-1, 0]]", ["A1", "A3"], 0),  # beta3 = 0, k > 1
        ("[[1, 1], [1, 1]]", "[[0, -1], [-1, -1]]", ["A1", "A3"], 0),  # beta1 = 0
        ("[[1, 0], [0, 0]]", "[[1, 0], [0, 0]]", ["A2", "A3"], 1),  # rho = 0: no gain
        ("[[1, 1], [1, 1]]", "[[2, 0], [0, 3]]", ["PD"], 0),  # beta > 0
        ("[[1, 1], [1, 1]]", "[[-1, 0], [0, -2]]", ["infeasible"], 1),  # beta < 0
        ("[[0, 0], [0, 4]]", "[[1, 1], [1, -5]]", ["A3"], 0),  # alpha1 = 0, k > 3/2
    ],
)
def test_classify_cli_boundaries(alpha: str, beta: str, cases: list[str], code: int) -> None:
    result = runner.invoke(app, ["classify", "--alpha", alpha, "--beta", beta, "--json"])
    assert result.exit_code == code
    assert json.loads(result.stdout)["cases"] == cases


def test_classify_cli_bad_matrix_is_located() -> None:
    result = runner.invoke(app, ["classify", "--alpha", "[[1, 5/9], [5/9, 25^81]]", "--beta", "[[1, 0], [0, 1]]"])
    assert result.exit_code == 2
    assert result.stderr.startswith("<--alpha>:1:")
    assert "use ** for powers" in result.stderr
