"""Closed-loop figures, the equivalent linear feedback K and the usability warnings (issue 19).

Independent figures:

* K against central finite differences of the control law u(q, p) exactly as
  ``simulate`` evaluates it (:meth:`ClosedLoopField.evaluate`), on every systems/
  design that check passes with ``--correct``;
* ``A_cl = A_open - B K``: the closed loop of check (condition matrices, acl.assemble)
  against the open loop rebuilt here from the model (Hess V, dG/dq) and K;
* the Pendubot's K from issue 21, [-214.5, -195.8, -4.5, -2.5] in (q, qdot), and its
  zeta_min = 0.030 from issue 19 (both found there on independently written plants);
* the hand-made fixtures tests/data/ringing.yaml and slow_ringing.yaml, whose
  characteristic polynomials and K are derived by hand in their comments.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
from idapbc_cli.analysis.closed_loop import cm_linearize
from idapbc_cli.analysis.performance import Thresholds, fmt_duration
from idapbc_cli.analysis.simulate import compile_field
from idapbc_cli.base.errors import UsageError
from idapbc_cli.cli import app, exit_code
from idapbc_cli.model.gains import damping_matrix

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
SYSTEMS = ROOT / "systems"


def _decided(path: Path, **opts: object):  # type: ignore[no-untyped-def]
    """(system, the result whose linearization decided: the corrected one when there is one)."""
    system = load_system(path)
    res = check_system(system, CheckOptions(correct=True, **opts))  # type: ignore[arg-type]
    inner = res.correction.result if res.correction is not None and res.correction.result is not None else res
    return system, res, inner


def _fd_gain(system, inner) -> np.ndarray:  # type: ignore[no-untyped-def]
    """-du/dx at (q_d, 0) by central differences of simulate's law."""
    lin = inner.linearization
    cm = inner.matrices
    C = None if cm.C is None else np.array(cm.C.evalf(30).tolist(), dtype=float)
    field = compile_field(system, lin.gains, np.array(lin.Kv), correction=C)
    n = system.n
    x0 = np.concatenate([field.qd, np.zeros(n)])
    h = 1e-6
    cols = [(field.evaluate(x0 + h * e)[1] - field.evaluate(x0 - h * e)[1]) / (2 * h) for e in np.eye(2 * n)]
    return -np.array(cols).T


DESIGNS = ["pendubot", "acrobot", "cart_pole", "inertia_wheel", "ball_beam", "vtol", "cable_robot"]


@pytest.mark.parametrize("name", DESIGNS)
def test_feedback_is_the_law_differentiated(name: str) -> None:
    system, _, inner = _decided(SYSTEMS / f"{name}.yaml")
    K = np.array(inner.linearization.performance.feedback.K_qp)
    fd = _fd_gain(system, inner)
    assert K.shape == (system.m, 2 * system.n)
    assert np.allclose(K, fd, rtol=1e-6, atol=1e-6 * max(1.0, float(np.abs(K).max())))


@pytest.mark.parametrize("name", DESIGNS)
def test_closed_loop_is_open_loop_minus_BK(name: str) -> None:
    system, _, inner = _decided(SYSTEMS / f"{name}.yaml")
    lin, cm = inner.linearization, inner.matrices
    A_cl = cm_linearize(cm, lin.gains, np.array(lin.Kv))
    # The open loop rebuilt from the model: qdot = M^-1 p, pdot = -grad V + G(q) u* + G du.
    q = list(system.q)
    n = system.n
    ground = lambda X: np.array(sp.Matrix(system.ground(X)).evalf(30).tolist(), dtype=float)  # noqa: E731
    M = ground(system.M)
    G = ground(system.G)
    gradV = ground(sp.Matrix([sp.diff(system.V, x) for x in q])).reshape(-1)
    u_star = np.linalg.lstsq(G, gradV, rcond=None)[0]
    dGu = np.column_stack([ground(system.G.diff(x)) @ u_star for x in q])
    A_open = np.zeros((2 * n, 2 * n))
    A_open[:n, n:] = np.linalg.inv(M)
    A_open[n:, :n] = -ground(sp.hessian(system.V, q)) + dGu
    B = np.vstack([np.zeros_like(G), G])
    K = np.array(lin.performance.feedback.K_qp)
    assert np.allclose(A_cl, A_open - B @ K, atol=1e-9 * max(1.0, float(np.abs(A_cl).max())))
    # K in (q, qdot): p = M(q) qdot, so the p-block is multiplied by M(q_d).
    Kqd = np.array(lin.performance.feedback.K_qqdot)
    assert np.allclose(Kqd, np.hstack([K[:, :n], K[:, n:] @ M]))


def test_pendubot_figures_of_issues_19_and_21() -> None:
    _, res, inner = _decided(SYSTEMS / "pendubot.yaml")
    perf = inner.linearization.performance
    # issue 21: K = [-214.5, -195.8, -4.5, -2.5] at the default gains, corrected law, u ~ u* - K dx
    assert np.allclose(perf.feedback.K_qqdot, [[-214.5, -195.8, -4.5, -2.5]], atol=0.06)
    # issue 19: the slowest mode's damping ratio is 0.030
    assert perf.zeta_min == pytest.approx(0.030, abs=5e-4)
    assert perf.time_constant == pytest.approx(1 / -inner.linearization.max_real_part)
    assert [w.code for w in res.warnings if w.code in ("slow-decay", "low-damping")] == ["low-damping"]
    assert "but zeta_min 0.03" in res.reason


def _hand(k: float, Kv: float, v: float = 10.0) -> tuple[float, float, float]:
    """sigma, zeta_min and its |lambda| from the roots of the hand polynomial of ringing.yaml."""
    roots = np.roots([1.0, 2 * Kv / 7, 14 * k + 2 * v, 3 * Kv * v / 7, 21 * k * v])
    zeta = -roots.real / np.abs(roots)
    i = int(np.argmin(zeta))
    return float(-roots.real.max()), float(zeta[i]), float(abs(roots[i]))


def test_ringing_fixture_warns_low_damping_only() -> None:
    system = load_system(DATA / "ringing.yaml")
    res = check_system(system, CheckOptions())
    perf = res.linearization.performance
    sigma, zeta, w = _hand(1.0, 1.0)
    assert perf.sigma == pytest.approx(sigma, rel=1e-9)
    assert perf.zeta_min == pytest.approx(zeta, rel=1e-9)
    assert perf.omega_at_zeta_min == pytest.approx(w, rel=1e-9)
    assert perf.settling == pytest.approx(4 / sigma, rel=1e-9)
    assert perf.plant_time_scale == pytest.approx(1 / math.sqrt(20), rel=1e-12)
    assert perf.time_scale_source == "open-loop"
    assert np.allclose(perf.feedback.K_qp, [[21, 7, 2 / 7, -1 / 7]], rtol=1e-12)
    assert np.allclose(perf.feedback.K_qqdot, [[21, 7, 3 / 7, 1 / 7]], rtol=1e-12)
    assert res.verdict.value == "pass" and exit_code(res) == 0
    assert perf.warning_codes == ("low-damping",)
    assert [w.code for w in res.warnings] == ["eta-not-exact", "low-damping"]
    assert res.reason.endswith(f"but zeta_min {zeta:.2g}")
    # The threshold is the user's: below the design's zeta_min the warning goes, the verdict stays.
    quiet = check_system(system, CheckOptions(thresholds=Thresholds(min_damping=0.01)))
    assert quiet.linearization.performance.warning_codes == () and quiet.verdict is res.verdict


def test_slow_fixture_warns_slow_decay_in_minutes() -> None:
    system = load_system(DATA / "slow_ringing.yaml")
    res = check_system(system, CheckOptions())
    perf = res.linearization.performance
    sigma, zeta, _ = _hand(10.0, 1.0)
    assert perf.sigma == pytest.approx(sigma, rel=1e-9)
    assert perf.time_constant == pytest.approx(1 / sigma, rel=1e-9) and 1 / sigma > 100 / math.sqrt(20)
    assert perf.warning_codes == ("slow-decay", "low-damping")
    assert res.verdict.value == "pass"
    assert f"but time constant {fmt_duration(1 / sigma)} and zeta_min" in res.reason
    assert fmt_duration(1 / sigma) == "26.6 min"
    # A factor above tau / T_plant = 1598 s / 0.2236 s = 7147 silences slow-decay.
    loose = check_system(system, CheckOptions(thresholds=Thresholds(slow_factor=8000.0, min_damping=0.0)))
    assert loose.linearization.performance.warning_codes == ()


def test_fmt_duration_units() -> None:
    assert [fmt_duration(x) for x in (0.25, 41.0, 720.0, 29520.0, 3 * 86400.0)] == [
        "0.25 s", "41 s", "12 min", "8.2 h", "3 d",
    ]


def test_kv_option_changes_the_loop_as_the_hand_polynomial_says() -> None:
    system = load_system(DATA / "ringing.yaml")
    res = check_system(system, CheckOptions(kv="7/2"))
    sigma, zeta, _ = _hand(1.0, 3.5)
    assert res.linearization.Kv == [[3.5]]
    assert res.linearization.performance.sigma == pytest.approx(sigma, rel=1e-9)
    assert res.linearization.performance.zeta_min == pytest.approx(zeta, rel=1e-9)


@pytest.mark.parametrize(
    "value,message",
    [
        ("-1", "--kv: Kv is not positive definite: eigenvalues -1"),
        ("1,2;2,1", "--kv: Kv must be 1 x 1"),
        ("1;2", "--kv: Kv must be 1 x 1"),
        ("10000000000000", "out of range"),
        ("__import__('os')", "--kv: entry"),
        ("", "empty entry"),
    ],
)
def test_kv_refused_with_the_option_named(value: str, message: str) -> None:
    system = load_system(DATA / "ringing.yaml")
    with pytest.raises(UsageError, match=None) as exc:
        damping_matrix(system, value)
    assert message in exc.value.message


def test_kv_matrix_for_two_inputs() -> None:
    system = load_system(SYSTEMS / "cable_robot.yaml")
    assert damping_matrix(system, "2,0;0,3") == sp.Matrix([[2, 0], [0, 3]])
    assert damping_matrix(system, [[2, 0.5], [0.5, 3]]) == sp.Matrix([[2, sp.Rational(1, 2)], [sp.Rational(1, 2), 3]])
    assert damping_matrix(system, 2) == 2 * sp.eye(2)
    with pytest.raises(UsageError) as exc:
        damping_matrix(system, "1,2;2,1")
    assert exc.value.message == "--kv: Kv is not positive definite: eigenvalues -1, 3"
    with pytest.raises(UsageError) as exc:
        damping_matrix(system, "1,2;3,1", "kv=")
    assert exc.value.message.startswith("kv=: Kv is not symmetric")


def test_cli_kv_exit_2_and_thresholds() -> None:
    runner = CliRunner()
    bad = runner.invoke(app, ["check", str(DATA / "ringing.yaml"), "--kv", "-1,0;0,2"])
    assert bad.exit_code == 2 and "--kv: Kv must be 1 x 1" in bad.output
    bad = runner.invoke(app, ["check", str(DATA / "ringing.yaml"), "--kv", "-2"])
    assert bad.exit_code == 2 and "--kv: Kv is not positive definite: eigenvalues -2" in bad.output
    ok = runner.invoke(app, ["check", str(DATA / "ringing.yaml"), "--min-damping", "0.01"])
    assert ok.exit_code == 0 and "low-damping" not in ok.output
    warned = runner.invoke(app, ["check", str(DATA / "slow_ringing.yaml"), "--json"])
    assert warned.exit_code == 0
    import json

    doc = json.loads(warned.stdout)
    assert doc["linearization"]["figures"]["warnings"] == ["slow-decay", "low-damping"]
    assert {"slow-decay", "low-damping"} <= {w["code"] for w in doc["warnings"]}
    bad = runner.invoke(app, ["check", str(DATA / "ringing.yaml"), "--slow-decay-factor", "0"])
    assert bad.exit_code == 2 and "--slow-decay-factor" in bad.output


def test_api_kv_and_thresholds() -> None:
    import idapbc_cli as ip

    res = ip.check(str(DATA / "ringing.yaml"), kv=[[3.5]], min_damping=0.0)
    assert res.linearization.performance.sigma == pytest.approx(_hand(1.0, 3.5)[0], rel=1e-9)
    with pytest.raises(UsageError) as exc:
        ip.check(str(DATA / "ringing.yaml"), kv=-1)
    assert exc.value.message.startswith("kv=: Kv is not positive definite")
    md = res._repr_markdown_()
    assert "figures: sigma" in md and "K (u ~ u* - K dx)" in md


def test_sweep_columns_agree_with_check() -> None:
    import idapbc_cli as ip

    system = ip.load(str(SYSTEMS / "pendubot.yaml"))
    cols = ip.sweep(system, {"k": [2200.0, 3600.0]}, linearize=True, correct=True)
    for i, k in enumerate((2200.0, 3600.0)):
        res = ip.check(system, gains={"k": k}, correct=True)
        perf = res.correction.result.linearization.performance
        assert cols["sigma"][i] == pytest.approx(perf.sigma, rel=1e-9)
        assert cols["time_constant"][i] == pytest.approx(perf.time_constant, rel=1e-9)
        assert cols["settling_2pct"][i] == pytest.approx(perf.settling, rel=1e-9)
        assert cols["zeta_min"][i] == pytest.approx(perf.zeta_min, rel=1e-7)
        assert cols["omega_zeta_min"][i] == pytest.approx(perf.omega_at_zeta_min, rel=1e-7)
    # more gain, slower decay at Kv = 1 (issue 19's observation): the columns say so
    assert cols["sigma"][1] < cols["sigma"][0]


def test_sweep_over_kv_matches_check_with_kv() -> None:
    import idapbc_cli as ip

    system = ip.load(str(DATA / "ringing.yaml"))
    kvs = [0.5, 1.0, 3.5, 14.0]
    cols = ip.sweep(system, {"Kv": kvs}, linearize=True)
    for i, kv in enumerate(kvs):
        sigma, zeta, _ = _hand(1.0, kv)  # the hand polynomial of ringing.yaml
        assert cols["sigma"][i] == pytest.approx(sigma, rel=1e-9)
        assert cols["zeta_min"][i] == pytest.approx(zeta, rel=1e-9)
        assert cols["sigma"][i] == pytest.approx(ip.check(system, kv=kv).linearization.performance.sigma, rel=1e-9)
    # a fixed kv= is the same as a one-point grid
    fixed = ip.sweep(system, {"k": [1.0]}, linearize=True, kv=3.5)
    assert fixed["sigma"][0] == pytest.approx(cols["sigma"][2], rel=1e-12)


def test_sweep_over_a_kv_entry_refuses_a_non_definite_kv() -> None:
    import idapbc_cli as ip

    system = ip.load(str(SYSTEMS / "cable_robot.yaml"))
    cols = ip.sweep(system, {"Kv[1,2]": [-2.0, 0.5]}, linearize=True)
    # Kv = [[1, -2], [-2, 1]] has the eigenvalues -1 and 3: the point fails Kv_pd, as check --kv refuses it
    assert list(cols["reason"]) == ["model:Kv_pd", "marginal-exact"]
    res = ip.check(system, kv=[[1, 0.5], [0.5, 1]])
    assert res.linearization.max_real_part == pytest.approx(cols["max_re"][1], abs=1e-12)
    # the API names its keyword (the command line says --linearize: tests/test_naming.py)
    with pytest.raises(UsageError, match=r"^grid Kv\[1,1\]: Kv enters only the linearized closed loop: add linearize=True$"):
        ip.sweep(system, {"Kv[1,1]": [1.0]})
    with pytest.raises(UsageError, match="the same entry as Kv"):
        ip.sweep(system, {"Kv[1,2]": [1.0], "Kv[2,1]": [1.0]}, linearize=True)
    with pytest.raises(UsageError, match="Kv is 2 x 2"):
        ip.sweep(system, {"Kv[3,1]": [1.0]}, linearize=True)


def test_cli_sweep_grid_over_kv() -> None:
    runner = CliRunner()
    out = runner.invoke(
        app, ["sweep", str(DATA / "ringing.yaml"), "--linearize", "--grid", "Kv=0.5:14:4:log", "--format", "csv"]
    )
    assert out.exit_code == 0, out.output
    rows = [r for r in out.stdout.splitlines() if not r.startswith("#")]
    header = rows[0].split(",")
    assert header[1] == "Kv" and "sigma" in header and "zeta_min" in header
    last = dict(zip(header, rows[-1].split(","), strict=True))
    assert float(last["Kv"]) == 14.0
    assert float(last["sigma"]) == pytest.approx(_hand(1.0, 14.0)[0], rel=1e-9)


def test_sweep_warnings_time_scale_and_K_norm_match_check() -> None:
    import idapbc_cli as ip

    system = ip.load(str(DATA / "ringing.yaml"))
    cols = ip.sweep(system, {"k": [1.0, 10.0]}, linearize=True)
    assert list(cols["warnings"]) == ["eta-not-exact;low-damping", "eta-not-exact;slow-decay;low-damping"]
    assert cols["plant_time_scale"].tolist() == pytest.approx([1 / math.sqrt(20)] * 2, rel=1e-12)
    # |K| in (q, qdot) by hand: k (21, 7) and (3, 1)/7 (Kv = 1)
    hand = [math.hypot(21 * k, 7 * k, 3 / 7, 1 / 7) for k in (1.0, 10.0)]
    assert cols["K_norm"].tolist() == pytest.approx(hand, rel=1e-12)
    runner = CliRunner()
    out = runner.invoke(app, ["sweep", str(DATA / "ringing.yaml"), "--linearize", "--grid", "k=1:10:2",
                              "--min-damping", "0", "--slow-decay-factor", "8000"])
    assert out.exit_code == 0
    assert "slow-decay" not in out.stdout and "low-damping" not in out.stdout


def test_kv_decimal_literals_are_exact() -> None:
    system = load_system(DATA / "ringing.yaml")
    assert damping_matrix(system, "1e-3") == sp.Matrix([[sp.Rational(1, 1000)]])
    assert damping_matrix(system, "0.1") == sp.Matrix([[sp.Rational(1, 10)]])
    with pytest.raises(UsageError, match="expected finite numbers, found inf"):
        damping_matrix(system, "inf")


def test_vtol_without_gains_is_hurwitz_but_hours_slow(tmp_path: Path) -> None:
    # issue 19: with the gains line removed, check probes k2 = 3.3e-5 and passes with
    # max Re = -3.3e-5, a time constant of about 8 hours
    f = tmp_path / "vtol.yaml"
    f.write_text("".join(ln for ln in (SYSTEMS / "vtol.yaml").read_text().splitlines(True) if not ln.startswith("gains:")))
    _, res, inner = _decided(f)
    perf = inner.linearization.performance
    assert res.verdict.value == "pass"
    assert perf.sigma == pytest.approx(3.3e-5, rel=0.02)
    assert 7.5 * 3600 < perf.time_constant < 9 * 3600
    assert "slow-decay" in perf.warning_codes
    assert res.reason.endswith(f"but time constant {fmt_duration(perf.time_constant)}")
    assert fmt_duration(perf.time_constant).endswith(" h")


def test_controller_and_simulate_take_kv() -> None:
    import json

    import idapbc_cli as ip

    system = ip.load(str(SYSTEMS / "cable_robot.yaml"))
    code = ip.controller(system, kv="2,1/2;1/2,3")
    assert code.Kv == ((2.0, 0.5), (0.5, 3.0))
    with pytest.raises(UsageError, match="kv=: Kv is not positive definite: eigenvalues -1, 3"):
        ip.controller(system, kv=[[1, 2], [2, 1]])
    runner = CliRunner()
    out = runner.invoke(app, ["simulate", str(DATA / "ringing.yaml"), "--t", "1", "--kv", "7/2", "--json"])
    assert out.exit_code == 0, out.output
    # simulate --kv 7/2 integrates the law with Kv = 3.5 (not the file's 1): the same run as a field
    # compiled with that Kv, from simulate's default start q_d + 0.02, p = 0
    doc = json.loads(out.stdout)
    ref = compile_field(load_system(DATA / "ringing.yaml"), {"k": 1.0}, np.array([[3.5]]))
    from idapbc_cli.analysis.simulate import simulate as run_sim

    res, *_ = run_sim(ref, [0.02, 0.02], [0.0, 0.0], 1.0, gains={"k": 1.0})
    assert doc["final_state"] == pytest.approx(list(res.final_state), rel=1e-9, abs=1e-12)
    bad = runner.invoke(app, ["simulate", str(DATA / "ringing.yaml"), "--kv", "0"])
    assert bad.exit_code == 2 and "--kv: Kv is not positive definite: eigenvalues 0" in bad.output
