"""Effort: the peak |u - u*| per unit initial offset of the linearized loop (issue 21, item 3).

Independent figures:

* a hand-derived peak: the damped oscillator q' = p, p' = -w0^2 q + u with u = -kp p,
  started at q = 1, p = 0, has u(t) = kp (w0^2/w) e^{-a t} sin(w t) (a = kp/2,
  w^2 = w0^2 - a^2), whose largest value is kp w0 e^{-a t*} at tan(w t*) = w/a;
* the nonlinear peak: every corrected systems/ design that check passes with a hurwitz
  loop, closed on tests/oracle.py's plant (M, V, G read from the YAML and differentiated
  there) by the oracle's own law (3) minus C (q - q_d), integrated by scipy from an
  offset of 1e-3 in one coordinate (p = 0): the peak |u - u*| divided by 1e-3 approaches
  the linear figure (the nonlinear terms are O(offset) relative);
* one core for a stack: a stack of three loops gives, row by row, what each gives alone.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from oracle import build, correction, law, plant_field
from scipy.integrate import solve_ivp

from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
from idapbc_cli.analysis.effort import HORIZON_TIME_CONSTANTS, effort, peak_input_per_offset

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"


def _oscillator(w0: float, kp: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.array([[0.0, 1.0], [-(w0**2) - 0.0, -kp]])  # x = (q, p), M = 1, P = w0^2, G = 1
    K = np.array([[0.0, kp]])  # u = -kp p
    return A, K


def _hand_peak(w0: float, kp: float) -> float:
    a = kp / 2
    w = math.sqrt(w0**2 - a**2)
    t = math.atan2(w, a) / w
    return kp * w0 * math.exp(-a * t)


@pytest.mark.parametrize(("w0", "kp"), [(2.0, 1.0), (10.0, 0.3), (1.0, 1.9)])
def test_damped_oscillator_peak_is_the_hand_derived_one(w0: float, kp: float) -> None:
    A, K = _oscillator(w0, kp)
    e = effort(A, K)
    assert e is not None and e.resolved
    expect = _hand_peak(w0, kp)
    # the grid turns the fastest mode by 1/16 rad a step: the sampled peak is low by < 5e-4
    assert expect * (1 - 5e-4) <= e.peak[0][0] <= expect * (1 + 1e-12)
    assert e.horizon >= HORIZON_TIME_CONSTANTS / (kp / 2) * (1 - 1e-12)


def test_no_figure_without_decay() -> None:
    A, K = _oscillator(2.0, 0.0)  # undamped: sigma = 0
    assert effort(A, K) is None
    peak, T, dt, res = peak_input_per_offset(A[None], K[None])
    assert np.isnan(peak).all() and np.isnan(T).all() and not res.any()


def test_a_stack_gives_row_by_row_what_each_gives_alone() -> None:
    loops = [_oscillator(2.0, 1.0), _oscillator(2.0, 0.0), _oscillator(5.0, 3.0)]
    A = np.stack([a for a, _ in loops])
    K = np.stack([k for _, k in loops])
    peak, T, dt, res = peak_input_per_offset(A, K)
    sigmas = [0.5, None, 1.5]  # -max Re of q'' + kp q' + w0^2 q = 0 (underdamped): kp / 2
    for i, (a, k) in enumerate(loops):
        one = peak_input_per_offset(a[None], k[None])
        # each row is followed over its own horizon, 10 / sigma: its figure does not depend on
        # the other rows (a tune population judges each candidate as check judges it alone)
        np.testing.assert_array_equal(peak[i], one[0][0])
        np.testing.assert_array_equal(T[i], one[1][0])
        assert np.isnan(dt[i]) == np.isnan(one[2][0])
        s = sigmas[i]
        if s is not None:
            assert T[i] == pytest.approx(HORIZON_TIME_CONSTANTS / s, rel=1e-12)


def test_stop_above_leaves_a_point_once_it_breaks_the_bound() -> None:
    """tune's bound: rows that hold it get the full figure; rows that break it a lower bound
    above it (the hand-derived peak of the oscillator is the figure either side)."""
    loops = [_oscillator(2.0, 1.0), _oscillator(5.0, 3.0)]
    A = np.stack([a for a, _ in loops])
    K = np.stack([k for _, k in loops])
    hand = [_hand_peak(2.0, 1.0), _hand_peak(5.0, 3.0)]
    full = peak_input_per_offset(A, K)[0]
    bound = (hand[0] + hand[1]) / 2
    lo, hi = (0, 1) if hand[0] < hand[1] else (1, 0)
    cut = peak_input_per_offset(A, K, stop_above=bound)[0]
    np.testing.assert_array_equal(cut[lo], full[lo])  # holds the bound: the same figure
    assert bound < cut[hi][0, 0] <= full[hi][0, 0] <= hand[hi] * (1 + 1e-12)


DESIGNS = ["pendubot", "acrobot", "cart_pole", "inertia_wheel", "ball_beam", "vtol"]  # cable robot: marginal


def _corrected(name: str):  # type: ignore[no-untyped-def]
    system = load_system(SYSTEMS / f"{name}.yaml")
    res = check_system(system, CheckOptions(correct=True))
    assert res.correction is not None and res.correction.result is not None
    lin = res.correction.result.linearization
    assert lin is not None and lin.performance is not None
    return lin


@pytest.mark.parametrize("name", DESIGNS)
def test_linear_peak_is_the_small_offset_limit_of_the_nonlinear_peak(name: str) -> None:
    path = SYSTEMS / f"{name}.yaml"
    lin = _corrected(name)
    eff = lin.performance.effort
    assert eff is not None
    c = correction(build(path))
    u = law(path, {g: sp.Rational(v) for g, v in lin.gains.items()}, c.C, Kv=sp.Matrix(lin.Kv).applyfunc(sp.Rational))
    pf = plant_field(path)
    n = pf.n
    u_star = u(pf.qd, np.zeros(n))
    sigma = lin.performance.sigma
    # The linear peaks of these designs come within 1.5 s; a later one would make the nonlinear
    # peak over 5 s smaller than the linear figure, and the test fail.
    horizon = min(HORIZON_TIME_CONSTANTS / sigma, 5.0)
    a = 1e-3
    for i in range(n):
        x0 = np.concatenate([pf.qd, np.zeros(n)])
        x0[i] += a
        sol = solve_ivp(lambda t, x: pf.rhs(x, u(x[:n], x[n:])), (0.0, horizon), x0, method="DOP853",
                        rtol=1e-10, atol=1e-14, dense_output=True)
        assert sol.status == 0
        ts = np.arange(0.0, horizon, eff.dt)
        xs = sol.sol(ts)
        us = np.array([u(xs[:n, k], xs[n:, k]) for k in range(ts.size)])
        nonlinear = np.abs(us - u_star).max(axis=0) / a  # per input
        linear = np.array(eff.peak)[:, i]
        scale = max(1.0, float(np.abs(np.array(eff.peak)).max()))
        assert nonlinear == pytest.approx(linear, rel=1e-2, abs=1e-3 * scale), (name, i)


def test_effort_reaches_text_json_report_and_markdown_with_the_files_units() -> None:
    import json

    from typer.testing import CliRunner

    from idapbc_cli.cli import app

    path = SYSTEMS / "cart_pole.yaml"
    lin = _corrected("cart_pole")
    eff = lin.performance.effort
    assert eff is not None and eff.coordinate_units == ("rad", "m") and eff.input_units == ("1/(m*s^2)",)
    a, b = eff.peak[0]
    line = f"effort: peak |u - u*| per initial offset: {a:.4g} 1/(m*s^2) per rad of q1, {b:.4g} 1/(m*s^2) per m of q2"
    runner = CliRunner()
    text = runner.invoke(app, ["check", str(path), "--correct"])
    assert line in " ".join(text.stdout.split())  # unwrapped
    doc = json.loads(runner.invoke(app, ["check", str(path), "--correct", "--json"]).stdout)
    fig = doc["correction"]["linearization"]["figures"]["effort"]
    assert fig["peak_u_per_offset"] == [[pytest.approx(a, rel=1e-9), pytest.approx(b, rel=1e-9)]]
    assert fig["coordinate_units"] == ["rad", "m"] and fig["input_units"] == ["1/(m*s^2)"]
    import idapbc_cli as ip

    md = ip.check(ip.load(path), correct=True)._repr_markdown_()  # Jupyter
    assert line in " ".join(md.split())


def test_expm_agrees_with_scipy_and_check_loads_no_scipy() -> None:
    import subprocess
    import sys

    import scipy.linalg

    from idapbc_cli.analysis.effort import expm

    rng = np.random.default_rng(5)
    A = np.stack([rng.normal(size=(4, 4)) * s for s in (1e-3, 0.3, 1.0, 7.0, 40.0)])
    A[0] = np.array([[0.0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 0], [0, 0, 0, -2.0]])  # defective (a Jordan block)
    for a, e in zip(A, expm(A), strict=True):
        ref = scipy.linalg.expm(a)
        assert np.max(np.abs(e - ref)) <= 1e-12 * np.max(np.abs(ref)), a
    # the effort of a passing one-gain check does not pull scipy into the process (issue 22)
    code = (
        "import sys\nfrom idapbc_cli.analysis.check import CheckOptions, check_system, load_system\n"
        f"r = check_system(load_system({str(SYSTEMS / 'pendubot.yaml')!r}), CheckOptions(correct=True))\n"
        "assert r.correction.result.linearization.performance.effort is not None\n"
        "print('scipy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
