"""The named undamped modes of a marginal linearization (issue 21, item 6).

The cable robot's marginal pair is the out-of-plane swing: the mass hangs from the
line through both anchors, (0, 0, 0) and (b, 0, 0), i.e. the x-axis, at the distance
sqrt(y_d^2 + z_d^2) = |y_d| from it.  Swinging about that line (z) it is a pendulum of
length |y_d| under g: omega = sqrt(g / |y_d|), derived here from the file's parameters,
not from the package.  At z = 0 the z-components of both cable directions vanish, so
G^T M_d^-1 p has no z part: Kv cannot reach the swing.
"""

from __future__ import annotations

import json
import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

import idapbc_cli as ip
from idapbc_cli.analysis.modes import REACH_TOL, marginal_modes
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
CABLE = str(ROOT / "systems" / "cable_robot.yaml")


def _swing_frequency() -> float:
    params = yaml.safe_load((ROOT / "systems" / "cable_robot.yaml").read_text())["parameters"]
    g, y_d = Fraction(str(params["g"])), Fraction(str(params["y_d"]))
    assert y_d < 0
    return math.sqrt(g / abs(y_d))


def test_cable_robot_names_its_out_of_plane_swing() -> None:
    w = _swing_frequency()
    assert abs(w - 3.1321) < 1e-4  # the 0 +- 3.13i
    lin = ip.check(CABLE).linearization
    assert lin.verdict.value == "marginal"
    (mode,) = lin.modes
    assert mode.frequency == pytest.approx(w, rel=1e-12)
    assert mode.coordinates == ("z",)
    assert mode.shape == (0.0, 0.0, 1.0)
    assert mode.reached is False and mode.coupling == 0.0
    assert mode.multiplicity == 1


def test_no_damping_gain_moves_the_swing() -> None:
    # "Kv cannot reach it": the mode's eigenvalue is the same for another Kv, while the damped ones move
    a, b = ip.check(CABLE).linearization, ip.check(CABLE, kv="5,1;1,3").linearization
    assert b.modes[0].frequency == pytest.approx(a.modes[0].frequency, rel=1e-12)
    damped_a = sorted(z.real for z in a.eigenvalues if z.real < -1e-9)
    damped_b = sorted(z.real for z in b.eigenvalues if z.real < -1e-9)
    assert not np.allclose(damped_a, damped_b)


def test_check_text_json_and_markdown_name_the_mode() -> None:
    runner = CliRunner()
    text = runner.invoke(app, ["check", CABLE]).output
    assert "undamped mode: 0 +- 3.132i (3.132 rad/s), moves z; Kv cannot reach it" in text
    doc = json.loads(runner.invoke(app, ["check", CABLE, "--json"]).stdout)
    (mode,) = doc["linearization"]["marginal_modes"]
    assert mode["coordinates"] == ["z"] and mode["reached"] is False
    assert mode["frequency"] == pytest.approx(_swing_frequency(), rel=1e-10)
    assert "moves z" in ip.check(CABLE)._repr_markdown_()


def test_a_hurwitz_design_names_no_mode() -> None:
    r = ip.check(str(ROOT / "systems" / "pendubot.yaml"), correct=True)
    lin = r.correction.result.linearization
    assert lin.verdict.value == "hurwitz" and lin.modes == ()
    assert "marginal_modes" not in lin.as_dict()


def test_the_reach_criterion_on_hand_made_loops() -> None:
    # n = 1, an undamped oscillator whose momentum is the damping channel's (G = Md = 1):
    # Kv would act on it (as when a J2 cancels the damping), so it is reached, coupling 1
    w = 2.0
    A = np.array([[0.0, 1.0], [-w * w, 0.0]])
    (m,) = marginal_modes(A, np.linalg.eigvals(A), 1e-12, np.eye(1), np.ones((1, 1)), ["q"])
    assert m.frequency == pytest.approx(w) and m.reached and m.coupling == pytest.approx(1.0)
    # n = 2, G = e1: q1 damped by Kv, q2 undamped; the q2 mode is unreached whatever Kv is
    for kv in (1.0, 7.0):
        A = np.zeros((4, 4))
        A[:2, 2:] = np.eye(2)
        A[2:, :2] = -np.diag([1.0, 9.0])
        A[2, 2] = -kv
        ev = np.linalg.eigvals(A)
        (m,) = marginal_modes(A, ev, 1e-12, np.eye(2), np.array([[1.0], [0.0]]), ["q1", "q2"])
        assert m.frequency == pytest.approx(3.0) and m.coordinates == ("q2",)
        assert not m.reached and m.coupling <= REACH_TOL
