"""Badly scaled and mixed exact/float designs that ended as internal errors (issue 23, fuzz campaign).

Two findings of the controller fuzz campaign, both exit 4 from plain ``check``:

* an invariant ``x + sec(x) + (x/eps)**4`` with eps = 1e-20 makes alpha_1 about
  1e161 beside an alpha_2 of size 4; the common null space was ranked with one
  tolerance relative to the largest singular value of the stacked alphas, so
  alpha_2 counted as zero and Finsler's test contradicted the verified LMI;
* ``--set a1=sin(1)`` on the inertia wheel gives a float minimum-norm C beside
  exact sin(1) entries; the corrected beta_C mixed 15-digit Floats with symbols
  and formula (15) lost its digits against the exact bound.

docs/method.md, "Feasibility before choosing gains" (the null space does not
depend on the scale of an alpha) and "The exactness correction".
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from idapbc_cli.analysis.numeric import finsler
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()


def _cable_robot_with_huge_invariant(tmp_path: Path) -> Path:
    text = (ROOT / "systems" / "cable_robot.yaml").read_text()
    text = text.replace('{expr: "x", gain: k1}', '{expr: "x + sec(x) + (x/eps)**4", gain: k1}')
    text = text.replace("\n  b: 2 ", '\n  eps: "1/10**20"\n  b: 2 ')
    assert "eps" in text and "sec(x)" in text
    f = tmp_path / "cable_huge.yaml"
    f.write_text(text)
    return f


def test_the_common_null_space_does_not_depend_on_the_scale_of_an_alpha() -> None:
    # By hand: alpha_1 = c e1 e1^T, alpha_2 = e2 e2^T; the common null space is span(e3)
    # for every c > 0, so Finsler's test is the sign of beta_33 whatever c is.
    e = np.eye(3)
    a1, a2 = np.outer(e[0], e[0]), np.outer(e[1], e[1])
    for b33, expected in ((9.81, True), (-9.81, False)):
        B = np.diag([0.0, 0.0, b33])[None]
        for c in (1.0, 1e20, 1e161, 1e-150):
            assert bool(finsler([c * a1[None], 4 * a2[None]], B)[0]) is expected, (c, b33)


def test_a_huge_invariant_gradient_is_no_internal_error(tmp_path: Path) -> None:
    f = _cable_robot_with_huge_invariant(tmp_path)
    r = runner.invoke(app, ["check", str(f), "--gain", "k1=0.5", "--gain", "k2=5", "--json", "--deadline", "0"])
    assert r.exit_code in (0, 1, 3), r.output
    doc = json.loads(r.stdout)
    # grad z_1 = (4e80 + ..., 0, 0), grad z_2 = (0, -2, 0), beta = diag(0, 0, 981/100) at q_d
    # (systems/DERIVATIONS.md): the common null space is span(e3), where beta = 9.81 > 0.
    assert doc["finsler"]["feasible"] is True
    assert doc["finsler"]["null_dim"] == 1
    assert doc["finsler"]["restricted_eigenvalues"] == [9.81]


def test_a_float_correction_beside_irrational_entries_keeps_15_and_the_exact_bound_together() -> None:
    f = ROOT / "systems" / "inertia_wheel.yaml"
    r = runner.invoke(app, ["check", str(f), "--set", "a1=sin(1)", "--correct", "--json", "--deadline", "0"])
    assert r.exit_code in (0, 1), r.output
    bound = json.loads(r.stdout)["correction"]["bounds"]["k"]["lower"]
    # A second route: the sweep's float core at a1 = sin(1) rounded to a double.
    s = runner.invoke(
        app,
        ["sweep", str(f), "--grid", f"a1={math.sin(1.0)!r}:{math.sin(1.0)!r}:1", "--correct", "--format", "json",
         "--deadline", "0"],
    )
    assert s.exit_code in (0, 1), s.output
    row = json.loads(s.stdout)["rows"][0]
    assert abs(row["bound_k"] - bound) <= 1e-9 * bound
