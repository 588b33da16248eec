"""The corrected bounds of ``check --correct --json`` against the independent oracle (issue 18).

tests/oracle.py computes the exactness correction of docs/method.md without idapbc_cli:
X = Jg M^-1 M_d G_perp^T decides existence, and the minimum Frobenius-norm C is the exact
pseudo-inverse solution of the linear equations skew(J_C) = 0 (least squares on the skew
part), with J_C = M M_d^-1 (D + G C); beta_C = J_C; Finsler's test, the per-gain infima, the
cases (14) and the bound (15) are then recomputed with beta_C, and the corrected A_cl has
the stiffness M_d M^-1 H + D + G C.

For n = 2, m = 1 the test derives C a third way, in closed form: skew(J_C) = 0 is one
equation a . c = r, whose minimum-norm solution is c = r a / |a|^2.

The exact figures are pinned below as the oracle derives them (the CLI must agree with both).
The JSON's ``correction`` object carries no case, so the case is read from the text report.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from oracle import build, correction
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
runner = CliRunner()
R = sp.Rational

# Derived by tests/oracle.py (and, for the 2-DOF designs, by the closed form below).
PINNED: dict[str, dict[str, object]] = {
    "acrobot": {
        "C": [[R(-981, 500), R(2943, 500)]],
        "beta_C": [[R(-464013, 500), R(-301167, 1000)], [R(-301167, 1000), R(-97119, 1000)]],
        "bounds": {"k": R(1050651, 1000)},
        "cases": ["A1"],
        "rho": R(109, 200),
    },
    "cart_pole": {
        "C": [[R(-20601, 500), R(20601, 250)]],
        "beta_C": [[R(-314901, 250), R(-82404, 125)], [R(-82404, 125), R(-41202, 125)]],
        "bounds": {"k": R(41202, 125)},
        "cases": ["A1"],
        "rho": R(2943, 50),
    },
    "inertia_wheel": {
        "C": [[R(-15, 901), R(450, 901)]],
        "beta_C": [[R(-31490, 901), R(-1350, 901)], [R(-1350, 901), R(-45, 901)]],
        "bounds": {"k": R(45, 901)},
        "cases": ["A1"],
        "rho": R(10),
    },
    "vtol": {
        "C": [[R(183447, 34250), 0, R(33354, 17125)], [0, 0, 0]],
        "beta_C": [
            [R(-1467576, 393875), 0, R(4035834, 393875)],
            [0, 0, 0],
            [R(4035834, 393875), 0, R(-3370716, 393875)],
        ],
        "bounds": {"k1": R(1467576, 393875), "k2": R(0)},
        "cases": [],
        "rho": None,
    },
}
NAMES = sorted(PINNED)
_cache: dict[str, tuple[dict, str]] = {}


def _cli(name: str) -> tuple[dict, str]:
    """check --correct: the JSON document and the text report."""
    if name not in _cache:
        path = str(SYSTEMS / f"{name}.yaml")
        js = runner.invoke(app, ["check", path, "--correct", "--json"])
        tx = runner.invoke(app, ["check", path, "--correct"])
        assert js.exit_code == 0 and tx.exit_code == 0, (js.stdout, tx.stdout)
        _cache[name] = (json.loads(js.stdout), tx.stdout)
    return _cache[name]


def _closed_form_c(name: str) -> sp.Matrix:
    """n = 2, m = 1: C = r a / |a|^2 for the single equation a . c = r of skew(J_C) = 0."""
    o = build(SYSTEMS / f"{name}.yaml")
    c1, c2 = sp.symbols("c1 c2")
    JC = o.M * o.Md_inv * (o.D + o.G * sp.Matrix([[c1, c2]]))
    e = sp.expand(JC[0, 1] - JC[1, 0])
    a = sp.Matrix([[e.coeff(c1), e.coeff(c2)]])
    r = -(e - a[0] * c1 - a[1] * c2)
    return (a * r / (a * a.T)[0, 0]).applyfunc(sp.simplify)


@pytest.mark.parametrize("name", NAMES)
def test_oracle_derives_the_pinned_correction(name: str) -> None:
    o = build(SYSTEMS / f"{name}.yaml")
    c = correction(o)
    pin = PINNED[name]
    assert c.exists and c.C == sp.Matrix(pin["C"]) and c.J_C == sp.Matrix(pin["beta_C"])
    assert c.bounds == pin["bounds"] and c.schur == c.bounds  # two methods inside the oracle
    # J_C is symmetric and J_C - J = M M_d^-1 G C: the correction is in the range the law can reach.
    assert (c.J_C - o.J) == o.M * o.Md_inv * o.G * c.C
    # With a full set of invariants Finsler's test and rho do not move (docs/method.md).
    assert c.finsler is o.finsler is True
    if o.n == 2:
        assert c.C == _closed_form_c(name)
        assert c.two_by_two is not None and o.two_by_two is not None
        assert c.two_by_two.rho == o.two_by_two.rho == pin["rho"]
        assert c.two_by_two.cases == pin["cases"]
        # (15) per case equals the exact bound.
        assert all(sp.Max(b, 0) == c.bounds["k"] for b in c.two_by_two.bound15.values())
    # The correction only moves the bound (here: down for the 2-DOF designs, up for the VTOL's k1).
    for g, b in c.bounds.items():
        assert b is not None and o.bounds[g] is not None
        if o.n == 2:
            assert b < o.bounds[g]
    if name == "vtol":
        assert c.bounds["k1"] > o.bounds["k1"] and c.bounds["k2"] == o.bounds["k2"] == 0


@pytest.mark.parametrize("name", NAMES)
def test_check_correct_json_matches_the_oracle(name: str) -> None:
    o = build(SYSTEMS / f"{name}.yaml")
    c = correction(o)
    doc, _ = _cli(name)
    cj = doc["correction"]
    assert cj["exists"] is True
    assert sp.Matrix([[sp.Rational(e) for e in row] for row in cj["C_exact"]]) == c.C
    assert np.array(cj["C"]) == pytest.approx(np.array(c.C.evalf(20).tolist(), dtype=float), rel=1e-15, abs=0)
    assert c.J_C is not None
    assert np.array(cj["beta"]) == pytest.approx(np.array(c.J_C.evalf(20).tolist(), dtype=float), rel=1e-14, abs=1e-12)
    assert cj["skew_residual"] == 0.0
    assert set(cj["bounds"]) == set(c.bounds)
    for g, b in c.bounds.items():
        assert b is not None
        tb = cj["bounds"][g]
        assert sp.Rational(tb["exact"]) == b and tb["strict"] is True and tb["upper"] is None
        assert tb["lower"] == pytest.approx(float(b), rel=1e-15, abs=0)
    # The corrected linearization at the corrected probe (the file's gains, else twice the bound).
    probe = c.probe(o)
    lin = o.linearize(probe, c.C)
    lj = cj["linearization"]
    assert lj["gains"] == pytest.approx({g: float(v) for g, v in probe.items()}, rel=1e-15)
    assert lj["verdict"] == lin.verdict == "hurwitz"
    assert lj["max_real_part"] == pytest.approx(lin.max_re, rel=1e-9)
    assert cj["verdict"] == "pass" and doc["verdict"] == "pass" and doc["exit_code"] == 0


@pytest.mark.parametrize("name", NAMES)
def test_check_correct_text_reports_the_oracles_case(name: str) -> None:
    # The case of (14) with beta_C: only the text report carries it.
    c = correction(build(SYSTEMS / f"{name}.yaml"))
    _, text = _cli(name)
    section = text.split("Exactness correction", 1)[1]
    m = re.search(r"^\s+case ([A-Z0-9, ]+?)\s+rho = (\S+)", section, re.M)
    if c.two_by_two is None:
        assert m is None
        return
    assert m is not None, section
    assert m.group(1).split(", ") == c.two_by_two.cases
    assert sp.Rational(m.group(2)) == c.two_by_two.rho
