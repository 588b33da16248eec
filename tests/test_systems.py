"""The benchmark library: every file validates, key figures are pinned, the README table is current."""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

from idapbc_cli.analysis.check import CheckOptions, load_system, run_check
from idapbc_cli.analysis.model_checks import CheckStatus, run_checks
from idapbc_cli.output.render import TABLE_BEGIN, TABLE_END, systems_table

SYSTEMS = Path(__file__).resolve().parents[1] / "systems"
FILES = sorted(SYSTEMS.glob("*.yaml"))
R = sp.Rational

# Figures derived independently by the systems' derivation scripts (systems/DERIVATIONS.md),
# and for the Pendubot printed in the paper (rho = 6.91). tests/oracle.py, a plain-sympy
# reimplementation in the repository, reproduces every one of them
# (tests/test_oracle.py::test_oracle_reproduces_the_pinned_figures).
EXPECTED = {
    "acrobot": {"cases": ["A1"], "rho": R(109, 200), "bounds": {"k": "432621/200"}, "verdict": "fail"},
    "ball_beam": {"cases": ["A1", "A3"], "rho": R(981, 100), "bounds": {"k": "981/100"}, "verdict": "fail"},
    "cable_robot": {"cases": [], "rho": None, "bounds": {"k1": "0", "k2": "0"}, "verdict": "pass"},
    "cart_pole": {"cases": ["A1", "A3"], "rho": R(2943, 50), "bounds": {"k": "144207/50"}, "verdict": "fail"},
    "inertia_wheel": {"cases": ["A1", "A3"], "rho": R(10), "bounds": {"k": "9/160"}, "verdict": "fail"},
    "pendubot": {"cases": ["A1"], "rho": R(560, 81), "bounds": {"k": "68445/28"}, "verdict": "fail"},
    "vtol": {"cases": [], "rho": None, "bounds": {"k1": "567018/330625", "k2": "0"}, "verdict": "fail"},
}
BETA = {
    "acrobot": [[R(-36297, 40), R(-65727, 200)], [R(-65727, 200), R(-2943, 25)]],
    "cart_pole": [[R(-79461, 50), R(-20601, 50)], [R(-20601, 50), 0]],
    "inertia_wheel": [[-35, R(-3, 4)], [R(-3, 4), 0]],
    "ball_beam": [[0, R(981, 100)], [R(981, 100), R(-981, 100)]],
    "pendubot": [[-550, -420], [-420, -290]],
}


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_every_model_check_passes(path: Path) -> None:
    checks = run_checks(load_system(path))
    bad = [c for c in checks if c.status not in (CheckStatus.PASS,)]
    assert not bad, bad


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_key_figures(path: Path) -> None:
    r = run_check(path)
    exp = EXPECTED[path.stem]
    assert r.cases == exp["cases"]
    if exp["rho"] is not None:
        assert r.two_by_two is not None and r.two_by_two.rho == exp["rho"]
    assert {g: b.exact for g, b in r.bounds.items()} == exp["bounds"]
    assert r.verdict.value == exp["verdict"]
    if path.stem in BETA:
        assert r.matrices is not None and r.matrices.beta == sp.Matrix(BETA[path.stem])


def test_readme_table_is_current() -> None:
    text = (SYSTEMS / "README.md").read_text()
    block = text.split(TABLE_BEGIN, 1)[1].split(TABLE_END, 1)[0]
    assert block == "\n" + systems_table([run_check(f, CheckOptions(correct=True)) for f in FILES]), (
        "systems/README.md is out of date: run idapbc table systems/*.yaml --update systems/README.md"
    )
