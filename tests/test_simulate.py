"""`idapbc simulate`: the nonlinear closed loop (1)+(3), independent of the linearization code.

The vector field in simulate.py is assembled numerically from M, dM/dq, V, G and
the invariants; closed_loop.linearize is the docs/method.md formula. Their agreement at
(q_d, 0) to 1e-8 is a check of both.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
from idapbc_cli.analysis.closed_loop import linearize
from idapbc_cli.analysis.simulate import compile_field, simulate
from idapbc_cli.base.exact import to_numpy as _np
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
DATA = Path(__file__).resolve().parent / "data"
runner = CliRunner()


def _fd_jacobian(field, x0: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    n2 = x0.size
    J = np.zeros((n2, n2))
    for i in range(n2):
        e = np.zeros(n2)
        e[i] = h
        J[:, i] = (field.rhs(0.0, x0 + e) - field.rhs(0.0, x0 - e)) / (2 * h)
    return J


@pytest.mark.parametrize(
    "path",
    [SYSTEMS / "pendubot.yaml", SYSTEMS / "cart_pole.yaml", SYSTEMS / "vtol.yaml", SYSTEMS / "cable_robot.yaml", SYSTEMS / "ball_beam.yaml", DATA / "coupled_stable.yaml"],
    ids=lambda p: p.stem,
)
def test_linearization_matches_finite_differences_of_the_simulated_field(path: Path) -> None:
    s = load_system(path)
    r = check_system(s, CheckOptions())
    assert r.linearization is not None and r.matrices is not None
    gains = r.linearization.gains
    cm = r.matrices
    H = sum(gains[g] * _np(cm.alpha[g]) for g in cm.gains)
    A = linearize(_np(cm.M), _np(cm.Md), _np(cm.G), _np(cm.G_perp), _np(cm.Jg), H, np.eye(s.m))
    field = compile_field(s, gains)
    x0 = np.concatenate([field.qd, np.zeros(s.n)])
    assert np.allclose(field.rhs(0.0, x0), 0.0, atol=1e-12)  # q_d is an equilibrium of the loop
    J = _fd_jacobian(field, x0)
    assert np.linalg.norm(J - A) <= 1e-8 * np.linalg.norm(A)


def test_cable_robot_stays_bounded() -> None:
    s = load_system(SYSTEMS / "cable_robot.yaml")
    field = compile_field(s, {"k1": 10.0, "k2": 10.0})
    q0 = field.qd + np.array([0.05, -0.05, 0.05])
    res, T, X, U = simulate(field, q0, np.zeros(3), 30.0, samples=601)
    assert res.completed and res.blew_up_at is None
    dist = np.linalg.norm(X[:, :3] - field.qd, axis=1)
    # Marginal (undamped z swing) but bounded: never far beyond the initial offset.
    assert dist.max() < 3 * np.linalg.norm(q0 - field.qd)
    assert res.Hd_end <= res.Hd_start * (1 + 1e-6)


def test_unstable_design_diverges() -> None:
    # Ball and beam at its probe: linearization max Re = 1.2 > 0 (see systems/README.md).
    s = load_system(SYSTEMS / "ball_beam.yaml")
    r = check_system(s, CheckOptions())
    assert r.linearization is not None and r.linearization.verdict.value == "unstable"
    field = compile_field(s, r.linearization.gains)
    q0 = field.qd + 1e-4
    res, T, X, U = simulate(field, q0, np.zeros(2), 6.0, samples=121)
    d0 = np.linalg.norm(q0 - field.qd)
    # exp(1.2 * 6) ~ 1300: the offset grows by far more than 100x within 6 s.
    assert res.completed
    assert res.final_distance > 100 * d0


def test_cli_simulate_csv_and_summary(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "cable_robot.yaml"), "--t", "2", "--samples", "21", "--csv", str(out)])
    assert result.exit_code == 0, result.output
    assert "final distance to q_d" in result.output and "LSODA" in result.output
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t", "q_x", "q_y", "q_z", "p_x", "p_y", "p_z", "u1", "u2", "H_d"]
    assert len(rows) == 22 and float(rows[-1][0]) == pytest.approx(2.0)


def test_cli_simulate_csv_that_cannot_be_written_exits_2(tmp_path: Path) -> None:
    # It was an "internal error" (exit 4): the CSV was opened with a bare open().
    out = tmp_path / "no" / "sim.csv"
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "cable_robot.yaml"), "--t", "0.1", "--csv", str(out)])
    assert result.exit_code == 2
    assert result.stderr.strip() == f"--csv {out}: cannot write in {out.parent}: No such file or directory"


def test_cli_simulate_unknown_names_exit_2() -> None:
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "pendubot.yaml"), "--q0", "q3=0.1"])
    assert result.exit_code == 2
    assert "--q0 q3: unknown name 'q3' (valid: q1, q2)" in result.output
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "pendubot.yaml"), "--gain", "kk=1"])
    assert result.exit_code == 2
    assert "unknown gain 'kk'" in result.output
    assert "Traceback" not in result.output


def test_blow_up_is_reported_not_raised() -> None:
    s = load_system(SYSTEMS / "ball_beam.yaml")
    field = compile_field(s, {"k": 19.62})
    res, T, X, U = simulate(field, field.qd + 0.5, np.zeros(2), 200.0, samples=401)
    # Far from q_d the ball leaves the region where M_d^-1 stays regular: the run stops
    # (blown up or stalled) with the time it happened, and the rows so far are finite.
    assert res.stop_reason in ("blew up", "stalled")
    assert res.blew_up_at is not None and 0 < res.blew_up_at < 200
    assert np.all(np.isfinite(X))


def test_plot_written(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    out = tmp_path / "run.png"
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "cable_robot.yaml"), "--t", "1", "--samples", "11", "--plot", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_field_takes_kv_from_the_one_accessor(monkeypatch: pytest.MonkeyPatch) -> None:
    """Kv as floats is decided once (System.kv_floats, issue 18): simulate's field uses it
    rather than converting the file's Kv itself."""
    from idapbc_cli.model.system import System

    s = load_system(DATA / "kv_matrix.yaml")
    # The file's Kv = [["kv", "1/2"], ["1/2", 1]] with kv = 2 (read off the file).
    assert np.array_equal(compile_field(s, {"k": 3.0}).Kv, np.array([[2.0, 0.5], [0.5, 1.0]]))
    other = np.array([[7.0, 0.0], [0.0, 7.0]])
    monkeypatch.setattr(System, "kv_floats", lambda self: other)
    assert np.array_equal(compile_field(s, {"k": 3.0}).Kv, other)


def test_q0_sets_only_the_named_coordinates() -> None:
    """Issue 21 item 7: ``--q0 x=1.1`` starts x at 1.1 and every other coordinate at q_d
    (the file's x_d = 1, y_d = -1, z_d = 0); before, they started at q_d + 0.02."""
    import json

    result = runner.invoke(app, ["simulate", str(SYSTEMS / "cable_robot.yaml"), "--q0", "x=1.1", "--t", "0.1", "--samples", "3", "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["q0"] == [1.1, -1.0, 0.0]
    # without --q0 the default offset of 0.02 in each coordinate stays
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "cable_robot.yaml"), "--t", "0.1", "--samples", "3", "--json"])
    assert json.loads(result.stdout)["q0"] == pytest.approx([1.02, -0.98, 0.02])


@pytest.mark.parametrize(
    ("value", "line"),
    [
        ("nan", "<--q0 x>:1:1: x: unknown name 'nan'; declared names: m, g, b, x_d, y_d"),
        ("inf", "<--q0 x>:1:1: x: unknown name 'inf'; declared names: m, g, b, x_d, y_d"),
        ("1e400", "<--q0 x>:1:1: x: expected a finite real number, found 1e400"),
        (" sqrt(-1)", "<--q0 x>:1:2: x: expected a finite real number, found sqrt(-1)"),
        ("1/0", "<--q0 x>:1:1: x: division by zero in '1/0'"),
    ],
)
def test_q0_takes_finite_numbers_only_with_a_located_error(value: str, line: str) -> None:
    """``--q0`` / ``--p0`` go through the one NAME=VALUE parser (model/gains.py,
    parse_numbers): a value that is no finite real number is invalid input, exit 2, located
    in the option as ``--gain`` is.  Before, simulate's own parser took float(): ``nan``
    reached the integrator and the run ended as an internal error (exit 4)."""
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "cable_robot.yaml"), "--q0", f"x={value}", "--t", "0.1", "--samples", "3"])
    assert result.exit_code == 2, result.output
    assert result.stderr.splitlines() == [line]


def test_q0_values_are_exact_decimals_or_expressions() -> None:
    """A value is read as the expression parser reads a gain: ``pi/4`` is pi/4 (float() refused
    it), ``1e-3`` is the decimal 1/1000, and ``,`` splits pairs but not a function's arguments."""
    import json
    import math

    from idapbc_cli.model.gains import parse_numbers

    s = load_system(SYSTEMS / "cable_robot.yaml")
    assert parse_numbers(["x=pi/4,y=1e-3", "z=-2.5"], ["x", "y", "z"], "q0", s) == {"x": math.pi / 4, "y": 0.001, "z": -2.5}
    # a parameter of the file is a name too, at its value (g = 9.81 in cable_robot.yaml)
    assert parse_numbers(["x=g/2"], ["x"], "q0", s) == {"x": 9.81 / 2}
    result = runner.invoke(app, ["simulate", str(SYSTEMS / "cable_robot.yaml"), "--q0", "x=pi/4", "--t", "0.1", "--samples", "3", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["q0"][0] == math.pi / 4
