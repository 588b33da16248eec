"""ip.linearize, ip.simulate and ip.region: the API's interop results against independent figures.

* ``A_cl`` of ``ip.linearize`` (state (q - q_d, qdot)) against central differences of the
  law as ``simulate`` integrates it, taken directly in (q, qdot) (p = M(q) qdot with M(q)
  evaluated from the file's entries here);
* the ``control.StateSpace`` objects: poles against the eigenvalues of A_cl, the loop
  ``K (sI - A_open)^-1 B`` closed by unity feedback against A_cl, and an LQR design on
  ``(A_open, B)`` whose closed loop has the eigenvalues ``control.lqr`` reports;
* ``ip.simulate`` and ``ip.region`` against the JSON of ``idapbc simulate`` and
  ``idapbc region``;
* region's ``--kv`` errors are check's, line for line.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np
import pytest
import sympy as sp
from typer.testing import CliRunner

import idapbc_cli as ip
from idapbc_cli.analysis.check import load_system
from idapbc_cli.analysis.simulate import compile_field
from idapbc_cli.base.errors import MissingPackageError
from idapbc_cli.base.reprs import MAX_REPR
from idapbc_cli.cli import app
from idapbc_cli.design.controller import file_correction
from idapbc_cli.output.render import to_json
from idapbc_cli.output.render_region import region_dict

runner = CliRunner()


def _fd_jacobian_qqdot(path: str, lm: Any, correct: bool) -> np.ndarray:
    """d/dx (q', qdot') at x_d, x = (q, qdot), by central differences of simulate's field."""
    system = load_system(path)
    corr = file_correction(system, force=correct)
    field = compile_field(system, lm.gains, np.array(lm.Kv), correction=None if corr is None else corr.C_float())
    q = list(system.q)
    M_of = sp.lambdify(q, system.M.xreplace(system.param_values), modules="numpy")
    n = len(q)
    qd = np.array(system.qd_floats())

    def f(x: np.ndarray) -> np.ndarray:
        qq, qdot = x[:n], x[n:]
        M = np.array(M_of(*qq), dtype=float)
        xdot, _, _ = field.evaluate(np.concatenate([qq, M @ qdot]))
        # qdot' = M^-1 (p' - Mdot qdot); Mdot qdot is quadratic in qdot and drops out at qdot = 0
        return np.concatenate([xdot[:n], np.linalg.solve(M, xdot[n:])])

    x0 = np.concatenate([qd, np.zeros(n)])
    J = np.zeros((2 * n, 2 * n))
    for j in range(2 * n):
        h = 1e-6 * max(1.0, abs(x0[j]))
        e = np.zeros(2 * n)
        e[j] = h
        J[:, j] = (f(x0 + e) - f(x0 - e)) / (2 * h)
    return J


@pytest.mark.parametrize(("path", "correct"), [("systems/pendubot.yaml", True), ("systems/cable_robot.yaml", False)])
def test_linearize_A_cl_is_the_jacobian_of_the_simulated_law(path: str, correct: bool) -> None:
    lm = ip.linearize(path, correct=correct)
    J = _fd_jacobian_qqdot(path, lm, correct)
    scale = max(1.0, float(np.linalg.norm(J)))
    assert np.linalg.norm(lm.A_cl - J) <= 1e-8 * scale, (lm.A_cl, J)  # measured: 3e-11
    # the open loop and K reproduce it: A_cl = A_open - B K, and K is check's K in (q, qdot)
    assert np.allclose(lm.A_open - lm.B @ lm.K, lm.A_cl, atol=1e-9 * scale)
    r = ip.check(path, correct=correct, margins=False)
    judged = r.correction.result if r.correction is not None and r.correction.result is not None else r
    assert np.allclose(lm.K, np.array(judged.linearization.performance.feedback.K_qqdot), rtol=1e-12, atol=0)
    assert lm.state_order == "(q - q_d, qdot)"
    n = len(lm.coordinates)
    assert lm.states == (*lm.coordinates, *(f"{c}_dot" for c in lm.coordinates))
    assert np.array_equal(lm.A_cl[:n, n:], np.eye(n)) and not lm.A_cl.flags.writeable


def test_pendubot_K_is_issue_21s_figure() -> None:
    # issue 21, on an independently written plant: K = [-214.5, -195.8, -4.5, -2.5]
    lm = ip.linearize("systems/pendubot.yaml", correct=True)
    assert np.allclose(lm.K[0], [-214.5, -195.8, -4.5, -2.5], atol=0.05)


def _control() -> Any:
    return pytest.importorskip("control", reason="python-control is not installed (pip install 'idapbc[control]')")


def test_state_space_poles_are_the_eigenvalues_of_A_cl() -> None:
    control = _control()
    lm = ip.linearize("systems/pendubot.yaml", correct=True)
    poles = np.sort_complex(np.asarray(control.poles(lm.closed_loop), dtype=complex))
    assert np.allclose(poles, np.sort_complex(np.linalg.eigvals(lm.A_cl)), atol=1e-9)
    assert np.allclose(poles, np.sort_complex(np.array(lm.eigenvalues)), atol=1e-8)
    ol = np.sort_complex(np.asarray(control.poles(lm.open_loop), dtype=complex))
    assert np.allclose(ol, np.sort_complex(np.linalg.eigvals(lm.A_open)), atol=1e-9)
    # closing the broken loop K (sI - A_open)^-1 B by unity negative feedback is A_cl
    fb = control.feedback(lm.open_loop, control.ss([], [], [], np.array(lm.K)))
    assert np.allclose(np.sort_complex(np.asarray(control.poles(fb), dtype=complex)), poles, atol=1e-8)
    assert list(lm.closed_loop.state_labels) == list(lm.states)
    gm, pm, *_ = control.margin(lm.loop)  # SISO: the margins of the equivalent feedback run
    assert np.isfinite(pm)


def test_lqr_on_the_open_loop_runs_and_is_stable() -> None:
    control = _control()
    lm = ip.linearize("systems/pendubot.yaml", correct=True)
    K_lqr, _, E = control.lqr(lm.A_open, lm.B, np.eye(4), np.eye(1))
    ev = np.linalg.eigvals(lm.A_open - lm.B @ np.asarray(K_lqr))
    assert np.allclose(np.sort_complex(ev), np.sort_complex(np.asarray(E, dtype=complex)), atol=1e-8)
    assert ev.real.max() < 0
    # the step response of the closed loop runs and settles (hurwitz)
    resp = control.initial_response(lm.closed_loop, T=np.linspace(0, 80, 801), X0=[0.01, 0, 0, 0])
    assert np.max(np.abs(np.asarray(resp.states)[:, -1])) < 0.01 * 0.01


def test_state_space_without_control_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    lm = ip.linearize("systems/cable_robot.yaml")
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(MissingPackageError, match=r"pip install 'idapbc\[control\]'"):
        _ = lm.closed_loop
    assert isinstance(MissingPackageError("x"), ip.IdapbcError)


def test_linearize_refuses_a_design_without_linearization() -> None:
    from idapbc_cli.analysis.linear import NotLinearizable

    with pytest.raises(NotLinearizable, match="no linearization at q_d"):
        ip.linearize(ip.load("systems/pendubot.yaml", set={"a1": None}))


def test_reprs_and_text_of_the_interop_results() -> None:
    lm = ip.linearize("systems/cable_robot.yaml")
    sim = ip.simulate("systems/pendubot.yaml", q0={"q1": 0.05}, horizon=1.0, samples=11)
    for obj in (lm, sim):
        assert len(repr(obj)) <= MAX_REPR
        assert str(obj).strip() and obj._repr_markdown_().strip()
    assert "undamped mode" in str(lm) and "moves z" in lm._repr_markdown_()
    assert repr(lm).startswith("LinearModel('cable_robot', verdict='marginal'")
    assert sim.q.shape == (11, 2) and sim.u.shape == (11, 1) and not sim.x.flags.writeable


@pytest.mark.parametrize("args", [["--q0", "q1=0.1"], ["--correct", "--p0", "q2=0.01"]])
def test_ip_simulate_is_the_commands_simulation(args: list[str]) -> None:
    out = runner.invoke(app, ["simulate", "systems/pendubot.yaml", "--json", "--t", "2", "--samples", "21", *args])
    assert out.exit_code == 0, out.output
    kw: dict = {"horizon": 2.0, "samples": 21, "correct": "--correct" in args}
    for opt, key in (("--q0", "q0"), ("--p0", "p0")):
        if opt in args:
            name, value = args[args.index(opt) + 1].split("=")
            kw[key] = {name: float(value)}
    sim = ip.simulate("systems/pendubot.yaml", **kw)
    assert to_json(sim.as_dict()) == out.stdout.strip()
    text = runner.invoke(app, ["simulate", "systems/pendubot.yaml", "--t", "2", "--samples", "21", *args])
    assert str(sim) == text.stdout.rstrip("\n")  # the corrected law's line included
    # --q0 sets only q1: q2 starts at q_d (0), the issue-21 fix, in the API too
    if "--q0" in args:
        assert sim.result.q0 == (0.1, 0.0)


def test_ip_region_is_the_commands_map() -> None:
    grid = ["--grid", "x=0.8:1.2:3", "--grid", "z=-0.2:0.2:3"]
    out = runner.invoke(app, ["region", "systems/cable_robot.yaml", *grid, "--horizon", "3", "--kv", "2", "--json"])
    assert out.exit_code == 0, out.output
    res = ip.region("systems/cable_robot.yaml", grid={"x": [0.8, 1.0, 1.2], "z": [-0.2, 0.0, 0.2]}, horizon=3.0, kv=2)
    assert to_json(region_dict(res)) == out.stdout.strip()
    doc = json.loads(out.stdout)
    assert doc["Kv"] == [[2.0, 0.0], [0.0, 2.0]]
    assert len(repr(res)) <= MAX_REPR and "converged" in str(res) and res._repr_markdown_().startswith("```text")


@pytest.mark.parametrize("kv", ["1,2;3", "nan", "1;0", "-1", "2,1;0,2"])
def test_region_kv_errors_are_checks(kv: str) -> None:
    check = runner.invoke(app, ["check", "systems/cable_robot.yaml", "--kv", kv])
    region = runner.invoke(app, ["region", "systems/cable_robot.yaml", "--kv", kv])
    assert check.exit_code == region.exit_code == 2
    line = [ln for ln in check.output.splitlines() if "--kv" in ln]
    assert line and line == [ln for ln in region.output.splitlines() if "--kv" in ln]


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: ip.simulate("systems/pendubot.yaml", q0={"q9": 0.1}), r"^q0= q9: unknown name 'q9' \(valid: q1, q2\)"),
        (lambda: ip.simulate("systems/pendubot.yaml", p0={"q1": "x"}), r"^p0\['q1'\]: expected a finite number"),
        (lambda: ip.simulate("systems/pendubot.yaml", horizon=-1), r"^horizon: expected a finite number > 0"),
        (lambda: ip.simulate("systems/pendubot.yaml", samples=1), r"^samples: expected a whole number >= 2"),
        (lambda: ip.region("systems/pendubot.yaml", grid={"q9": [0.0]}), r"^grid= q9: unknown coordinate 'q9'"),
        (lambda: ip.region("systems/pendubot.yaml", u_max=0), r"^u_max: expected a finite number > 0"),
        (lambda: ip.linearize("systems/pendubot.yaml", kv="1,2;3"), r"^kv=: the rows have different lengths"),
    ],
)
def test_api_arguments_are_named_in_messages(call: Any, message: str) -> None:
    with pytest.raises(ip.UsageError, match=message):
        call()


# ---------------------------------------------------------------------------- the design linearize judges


def test_linearize_set_is_the_file_edited_by_hand(tmp_path: Any) -> None:
    """``set=`` (on a path, and on top of a loaded System's own overrides) is the file with those values written in."""
    text = open("systems/pendubot.yaml", encoding="utf-8").read()
    # the two parameter lines, edited by hand: X0 27 -> 30 (it enters Md at q_d), c4 5 -> 6 (only the open loop)
    assert text.count("\n  X0: 27 ") == 1 and text.count("\n  c4: 5 ") == 1
    edited = tmp_path / "pendubot.yaml"
    edited.write_text(text.replace("\n  X0: 27 ", "\n  X0: 30 ").replace("\n  c4: 5 ", "\n  c4: 6 "), encoding="utf-8")
    by_hand = ip.linearize(str(edited), correct=True)
    nominal = ip.linearize("systems/pendubot.yaml", correct=True)
    assert not np.allclose(by_hand.A_cl, nominal.A_cl) and not np.allclose(by_hand.A_open, nominal.A_open)
    for lm in (
        ip.linearize("systems/pendubot.yaml", set={"X0": 30, "c4": "6"}, correct=True),
        ip.linearize(ip.load("systems/pendubot.yaml", set={"c4": 6}), set={"X0": 30}, correct=True),
    ):
        for name in ("A_cl", "A_open", "B", "K"):
            assert np.array_equal(getattr(lm, name), getattr(by_hand, name)), name
        assert lm.gains == by_hand.gains and lm.eigenvalues == by_hand.eigenvalues
    # check takes the same set= (one code path): its linearization is the edited file's too
    r = ip.check("systems/pendubot.yaml", set={"X0": 30, "c4": 6}, correct=True, margins=False)
    assert r.correction is not None and r.correction.result is not None
    assert r.correction.result.linearization.gains == by_hand.gains


def test_linearize_lmi_picks_checks_probe() -> None:
    """Without gains the probe is twice the bound: the exact 36855/53 (by hand, tests/test_check_correct.py)
    by default, the LMI's gain (just above it) with ``lmi=True``, as ``ip.check(lmi=True)`` judges."""
    plain = ip.linearize("systems/pendubot.yaml", correct=True)
    assert plain.gains["k"] == pytest.approx(2 * 36855 / 53, rel=1e-12)
    lmi = ip.linearize("systems/pendubot.yaml", correct=True, lmi=True)
    assert 2 * 36855 / 53 < lmi.gains["k"] < 2 * 36855 / 53 * (1 + 1e-4)
    r = ip.check("systems/pendubot.yaml", correct=True, lmi=True, margins=False)
    assert r.correction is not None and r.correction.result is not None
    assert lmi.gains == r.correction.result.linearization.gains
    assert not np.array_equal(lmi.A_cl, plain.A_cl)


def test_set_on_a_system_without_a_file_is_refused() -> None:
    q1, q2, g = sp.symbols("q1 q2 g")
    s = ip.System.from_sympy([q1, q2], sp.eye(2), g * sp.cos(q2), sp.Matrix([[1], [0]]), Md=sp.Matrix([[2, 1], [1, 3]]),
                             invariants=[(3 * q1 - q2, "k")], params={g: 1}, name="toy")
    for call in (ip.linearize, ip.check):
        with pytest.raises(ip.UsageError, match=r"^set: toy was built by System.from_sympy, which has no file"):
            call(s, set={"g": 2})


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"set": [1]}, r"^set: expected a mapping of name to value \(a dict\), got \[1\] \(list\)$"),
        ({"lmi": "yes"}, r"^lmi: expected True or False, got 'yes'$"),
        ({"objective": "fast"}, r"^objective: expected 'min-gain', 'max-margin' or 'feasible', got 'fast'$"),
        ({"objective": "max-margin"}, r"^objective='max-margin' needs k_max .*, got k_max=None$"),
        ({"objective": "max-margin", "k_max": -1}, r"^k_max: expected a finite number > 0, got -1$"),
    ],
)
def test_linearize_checks_its_design_arguments_as_check_does(kw: dict[str, Any], message: str) -> None:
    for call in (ip.linearize, ip.check):
        with pytest.raises(ip.UsageError, match=message):
            call("systems/pendubot.yaml", **kw)


def test_set_on_a_system_runs_under_the_deadline() -> None:
    """Rebuilding a System with ``set=`` is loading: out of time, check's result is inconclusive
    (the rebuild of the Pendubot takes well over a millisecond: sympy parses its 17 parameters)."""
    s = ip.load("systems/pendubot.yaml")
    r = ip.check(s, set={"X0": 30}, deadline=1e-3)
    assert (r.reason_code, r.system, r.verdict.value) == ("out-of-time", "pendubot", "inconclusive")
    with pytest.raises(ip.DeadlineExpired):
        ip.linearize(s, set={"X0": 30}, deadline=1e-3)
