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
from collections.abc import Iterator
from pathlib import Path

import pytest
from golden_noise import CABLE_OPTIMUM, hand_solver_patch, quiet, round_floats
from typer.testing import CliRunner

from idapbc_cli.analysis.check import run_check
from idapbc_cli.cli import app
from idapbc_cli.output.render import check_dict, check_text, to_json

GOLDEN = Path(__file__).resolve().parent / "golden"
REGEN = os.environ.get("IDAPBC_REGEN_GOLDEN") == "1"
runner = CliRunner()


def _golden(name: str, text: str) -> None:
    path = GOLDEN / name
    if REGEN:
        path.write_text(text)
    assert path.exists(), f"{path} missing: run with IDAPBC_REGEN_GOLDEN=1"
    assert text == path.read_text()


@pytest.fixture
def hand_solver() -> Iterator[None]:
    with hand_solver_patch():
        yield


@pytest.mark.parametrize("stem", ["pendubot", "cable_robot"])
def test_check_text_golden(stem: str, hand_solver: None) -> None:
    r = quiet(run_check(GOLDEN / f"{stem}.yaml"))
    _golden(f"check_{stem}.txt", check_text(r, color=False, width=100).replace(str(GOLDEN), "GOLDEN"))


@pytest.mark.parametrize("stem", ["pendubot", "cable_robot"])
def test_check_json_golden(stem: str, hand_solver: None) -> None:
    r = quiet(run_check(GOLDEN / f"{stem}.yaml"))
    doc = round_floats(check_dict(r))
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


def test_corrected_check_text_and_json_golden() -> None:
    # The Pendubot judged with the exactness correction (its figures are derived by hand in
    # tests/test_check_correct.py); the golden pins how text and JSON show them.
    from idapbc_cli.analysis.check import CheckOptions

    r = quiet(run_check(GOLDEN / "pendubot.yaml", CheckOptions(correct=True)))
    _golden("check_pendubot_corrected.txt", check_text(r, color=False, width=100).replace(str(GOLDEN), "GOLDEN"))
    doc = round_floats(check_dict(r))
    doc["file"] = Path(doc["file"]).name
    _golden("check_pendubot_corrected.json", to_json(doc) + "\n")


# ----------------------------------------------------------------------------- noise and layout

DATA = Path(__file__).resolve().parent / "data"
SYSTEMS = Path(__file__).resolve().parents[1] / "systems"


def _check(path: Path, *args: str) -> tuple[int, str]:
    from typer.testing import CliRunner

    from idapbc_cli.cli import app

    res = CliRunner().invoke(app, ["check", str(path), *args])
    return res.exit_code, res.stdout


def test_marginal_noise_prints_as_zero_with_its_threshold(tmp_path: Path) -> None:
    # marginal_rounding.yaml with V = sqrt(2) q2^2 / 2 (no coupling): A_cl has the factor
    # s^2 + sqrt(2), +-i 2^(1/4) = +-1.189i, on the axis; the entries are irrational, so the
    # 50-digit real parts are noise (about 1e-51) and print as 0 with the zero band.
    text = (DATA / "marginal_rounding.yaml").read_text()
    old = 'V: "1*(3/5*x1 - 4/5*x2)*(4/5*x1 + 3/5*x2) + 1/3*(4/5*x1 + 3/5*x2)**2/2"'
    assert old in text
    path = tmp_path / "irrational_marginal.yaml"
    path.write_text(text.replace(old, 'V: "sqrt(2)*(4/5*x1 + 3/5*x2)**2/2"'))
    code, out = _check(path)
    line = next(ln for ln in out.splitlines() if ln.startswith("  at k = 3"))
    assert line.startswith("  at k = 3, Kv = [[1.0]]: marginal  (max Re = 0 (|Re| <= ")
    assert "  eigenvalues: 0 + 1.189i, 0 - 1.189i, -0.5 + 1.658i, -0.5 - 1.658i" in out.splitlines()
    code, js = _check(path, "--json")
    doc = json.loads(js)
    assert doc["linearization"]["verdict"] == "marginal"
    assert 0 < abs(doc["linearization"]["max_real_part"]) <= 1e-40  # JSON keeps the number


def test_exactly_marginal_max_re_is_zero() -> None:
    # marginal_rounding.yaml: (s^2 + s + 3)(s^2 + 1/3), decided exactly, so max Re is exactly 0.
    code, out = _check(DATA / "marginal_rounding.yaml")
    assert "  at k = 3, Kv = [[1.0]]: marginal  (max Re = 0)" in out.splitlines()


def test_pde_residual_noise_prints_below_the_floor() -> None:
    # The Pendubot's (6) and (4) residuals are zero up to the 30-digit evaluation (~1e-31).
    code, out = _check(SYSTEMS / "pendubot.yaml")
    assert "max relative residual < 1e-25 at" in out
    assert "e-31" not in out and "e-30" not in out


def test_rank_two_bound_has_its_exact_text() -> None:
    # shared_gain.yaml: det(k alpha + beta) = 9 k^2 - (313/16) k, so k* = 313/144 (header).
    code, out = _check(DATA / "shared_gain.yaml")
    assert "  admissible: k > 2.17361  (= 313/144)   [exact one-gain bound]" in out.splitlines()
    code, js = _check(DATA / "shared_gain.yaml", "--json")
    assert json.loads(js)["bounds"]["k"]["exact"] == "313/144"


def test_lmi_and_eigenvalue_lines_wrap_under_their_label() -> None:
    code, out = _check(SYSTEMS / "vtol.yaml", "--objective", "max-margin", "--k-max", "100")
    lines = out.splitlines()
    i = next(k for k, ln in enumerate(lines) if ln.startswith("  LMI max_margin: "))
    assert lines[i + 1].startswith(" " * len("  LMI max_margin: ")) and lines[i + 1][len("  LMI max_margin: ")] != " "
    j = next(k for k, ln in enumerate(lines) if ln.startswith("  eigenvalues: "))
    assert lines[j + 1].startswith(" " * len("  eigenvalues: ")) and lines[j + 1][len("  eigenvalues: ")] != " "
