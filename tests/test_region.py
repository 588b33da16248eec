"""`idapbc region`: the vectorized map of where the closed loop converges (issue 21 item 1).

The map's integrator (one Dormand-Prince 5(4) over a stack of states, a step size per
row) is checked against scipy's ``solve_ivp`` run start by start with tight
tolerances (DOP853, rtol 1e-8, 100 times the map's): the classification of 200 sampled starts and their
times to converge agree.  The default horizon is checked against the eigenvalues of
a finite-difference Jacobian of the field, and the Lyapunov level against a fresh
sample drawn with another seed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from idapbc_cli.analysis.check import load_system
from idapbc_cli.analysis.region import (
    HORIZON_CAP,
    HORIZON_TIME_CONSTANTS,
    P_BOUND,
    Divergence,
    Outcome,
    default_horizon,
    integrate_starts,
    linearization,
    lyapunov_estimate,
    region_map,
)
from idapbc_cli.analysis.simulate import compile_field
from idapbc_cli.cli import app
from idapbc_cli.design.controller import file_correction

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
runner = CliRunner()

#: The corrected Pendubot at a gain above its corrected bound (any such gain does).
K_PENDUBOT = 1390.754716981132


@pytest.fixture(scope="module")
def pendubot() -> tuple[object, object, np.ndarray]:
    s = load_system(SYSTEMS / "pendubot.yaml")
    corr = file_correction(s, force=True)
    assert corr is not None
    field = compile_field(s, {"k": K_PENDUBOT}, correction=corr.C_float())
    A = linearization(s, {"k": K_PENDUBOT}, None, corr)
    return s, field, A


def _fd_jacobian(field, x0: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    J = np.zeros((x0.size, x0.size))
    for i in range(x0.size):
        e = np.zeros(x0.size)
        e[i] = h
        J[:, i] = (field.rhs(0.0, x0 + e) - field.rhs(0.0, x0 - e)) / (2 * h)
    return J


def _reference(field, x0: np.ndarray, T: float, tol: float, bound: float) -> tuple[int, float]:  # type: ignore[no-untyped-def]
    """One start with solve_ivp (DOP853, rtol 1e-8): (outcome index, time to converge or NaN).

    The first time ``|x - x_d| < tol`` is found on the dense output (a fine grid, then
    bisection), so that a dip inside one step is not missed; the bound is an event.
    """
    xd = np.concatenate([field.qd, np.zeros(field.n)])
    if np.linalg.norm(x0 - xd) < tol:
        return 0, 0.0

    n = field.n

    def out(t: float, x: np.ndarray) -> float:
        return min(bound - float(np.max(np.abs(x[:n] - xd[:n]))), P_BOUND - float(np.max(np.abs(x[n:]))))

    out.terminal = True  # type: ignore[attr-defined]
    with np.errstate(all="ignore"):
        sol = solve_ivp(field.rhs, (0.0, T), x0, method="DOP853", rtol=1e-8, atol=1e-10, events=[out], dense_output=True)
    t_stop = float(sol.t[-1])
    grid = np.linspace(0.0, t_stop, max(2, int(t_stop / 1e-3) + 1))
    d = np.linalg.norm(sol.sol(grid).T - xd, axis=1)
    below = np.flatnonzero(d < tol)
    if below.size:
        lo, hi = grid[below[0] - 1], grid[below[0]]
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if np.linalg.norm(sol.sol(mid) - xd) < tol:
                hi = mid
            else:
                lo = mid
        return 0, hi
    if len(sol.t_events[0]) or sol.status == -1 or not np.all(np.isfinite(sol.y)):
        return 1, float("nan")
    return 2, float("nan")


def test_map_agrees_with_solve_ivp_per_start(pendubot) -> None:  # type: ignore[no-untyped-def]
    """200 sampled starts: the same class, and the same time to converge (to 1e-4 s)."""
    _, field, _ = pendubot
    rng = np.random.default_rng(21)
    X0 = np.concatenate([rng.uniform(-1, 1, size=(200, 2)), np.zeros((200, 2))], axis=1)
    # a short horizon and a wide tolerance keep the 200 reference runs fast, with all three classes
    T, tol, bound = 1.0, 0.4, 1.2
    res = integrate_starts(field, X0, T, tol=tol, bound=bound)
    ref = [_reference(field, x, T, tol, bound) for x in X0]
    got = [int(o) for o in res.outcome]
    want = [c for c, _ in ref]
    assert got == want
    assert set(want) == {0, 1, 2}  # converged, diverged and not settled all occur
    tc = np.array([t for _, t in ref])
    conv = np.array(want) == 0
    assert np.allclose(res.t_converge[conv], tc[conv], rtol=0, atol=1e-4)
    assert np.all(np.isnan(res.t_converge[~conv]))
    # diverged rows were stopped by the bound: their last state is beyond it
    assert all(Divergence(list(Divergence)[k]) is Divergence.BOUND for k in res.divergence[np.array(want) == 1])


def test_default_horizon_is_ten_time_constants_of_the_linearization(pendubot) -> None:  # type: ignore[no-untyped-def]
    _, field, A = pendubot
    J = _fd_jacobian(field, np.concatenate([field.qd, np.zeros(2)]))
    sigma = -np.max(np.linalg.eigvals(J).real)
    T, tau = default_horizon(A)
    assert tau == pytest.approx(1 / sigma, rel=1e-5)
    assert T == pytest.approx(min(HORIZON_TIME_CONSTANTS / sigma, HORIZON_CAP), rel=1e-5)
    # a linearization that does not decay gets the cap
    assert default_horizon(np.array([[0.0, 1.0], [-1.0, 0.0]]))[0] == HORIZON_CAP


def test_lyapunov_level_holds_on_a_fresh_sample_and_is_nearly_the_largest(pendubot) -> None:  # type: ignore[no-untyped-def]
    _, field, A = pendubot
    est = lyapunov_estimate(field, A, 10.0, samples=20_000)
    assert est.available and est.c is not None and 0 < est.c < 10.0 and not est.capped
    P = np.asarray(est.P)
    assert np.allclose(A.T @ P + P @ A, -np.eye(4), atol=1e-8)
    xd = np.concatenate([field.qd, np.zeros(2)])
    L = np.linalg.cholesky(P)
    rng = np.random.default_rng(12345)  # not the estimate's seed

    def sample(c: float, k: int) -> tuple[np.ndarray, np.ndarray]:
        g = rng.standard_normal((k, 4))
        y = g / np.linalg.norm(g, axis=1, keepdims=True) * rng.random(k)[:, None] ** 0.25
        D = np.sqrt(c) * np.linalg.solve(L.T, y.T).T
        F = np.array([field.rhs(0.0, xd + dx) for dx in D])
        return D, 2 * np.einsum("na,ab,nb->n", D, P, F)

    D, vdot = sample(est.c, 2000)
    assert np.mean(vdot < 0) > 0.999  # a sampled estimate: a rare point between samples may fail
    # at twice the level, dV/dt >= 0 somewhere (the level was limited by such a point)
    D, vdot = sample(2 * est.c, 20_000)
    assert np.any(vdot >= 0)


def test_unstable_linearization_gives_no_estimate(pendubot) -> None:  # type: ignore[no-untyped-def]
    _, field, _ = pendubot
    est = lyapunov_estimate(field, np.diag([0.1, -1.0, -1.0, -1.0]), 1.0, samples=100)
    assert not est.available and "not hurwitz" in est.reason


def test_domain_plug_in_and_saturation(pendubot) -> None:  # type: ignore[no-untyped-def]
    s, field, A = pendubot

    class Box:
        description = "|q2| < 0.3"

        def inside(self, Q: np.ndarray) -> np.ndarray:
            return np.asarray(np.abs(Q[:, 1]) < 0.3)

    axes = (("q1", (0.0,)), ("q2", (0.1, 0.5)))
    r = region_map(field, A, file="f", system="pendubot", coordinates=("q1", "q2"), gains={"k": K_PENDUBOT},
                   axes=axes, horizon=1.0, domain=Box(), lyapunov_samples=0)  # fmt: skip
    assert r.divergences[1] is Divergence.DOMAIN and r.outcomes[1] is Outcome.DIVERGED
    assert r.domain == "|q2| < 0.3"
    r = region_map(field, A, file="f", system="pendubot", coordinates=("q1", "q2"), gains={"k": K_PENDUBOT},
                   axes=(("q1", (0.2, 0.4)), ("q2", (0.0,))), horizon=0.5, u_max=7.5, lyapunov_samples=0)  # fmt: skip
    assert max(r.peak_u) == pytest.approx(7.5)  # 500 N m per rad unsaturated: the clip binds
    unsat = region_map(field, A, file="f", system="pendubot", coordinates=("q1", "q2"), gains={"k": K_PENDUBOT},
                       axes=(("q1", (0.2, 0.4)), ("q2", (0.0,))), horizon=0.5, lyapunov_samples=0)  # fmt: skip
    # at t = 0 the law is -k-dependent stiffness times the offset: far above 7.5
    u0 = np.abs(field.evaluate(np.array([0.4, 0.0, 0.0, 0.0]))[1]).max()
    assert max(unsat.peak_u) >= u0 > 7.5


def test_cli_region_json_csv_and_png(tmp_path: Path) -> None:
    png, csv_path = tmp_path / "map.png", tmp_path / "map.csv"
    args = ["region", str(SYSTEMS / "pendubot.yaml"), "--correct", "--gain", f"k={K_PENDUBOT}", "--grid", "q1=-0.4:0.4:3",
            "--grid", "q2=-0.2:0.2:3", "--horizon", "20", "--json", "--csv", str(csv_path), "-o", str(png)]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["schema"] == "idapbc.region/1"
    assert doc["horizon"] == {"seconds": 20.0, "source": "given", "time_constant": pytest.approx(doc["horizon"]["time_constant"])}
    counts = doc["counts"]
    assert sum(counts.values()) == 9 and doc["converged_fraction"] == pytest.approx(counts["converged"] / 9)
    # the start at q_d has converged at t = 0
    centre = doc["starts"][4]
    assert centre["q"] == [0.0, 0.0] and centre["outcome"] == "converged" and centre["t_converge"] == 0.0
    rows = csv_path.read_text().splitlines()
    assert rows[0].split(",")[:4] == ["q1", "q2", "outcome", "reason"] and len(rows) == 10
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the conftest plugin validated the document as idapbc.region/1; the schema can also fail
    from conftest import validate_document

    assert validate_document(doc) == "idapbc.region/1"
    broken = json.loads(result.stdout)
    broken["starts"][0]["outcome"] = "escaped"
    with pytest.raises(AssertionError, match="violates idapbc.region/1"):
        validate_document(broken)
    del broken["lyapunov"]
    with pytest.raises(AssertionError, match="violates idapbc.region/1"):
        validate_document(broken)


def test_cli_region_text_states_the_default_horizon() -> None:
    result = runner.invoke(app, ["region", str(SYSTEMS / "pendubot.yaml"), "--correct", "--gain", f"k={K_PENDUBOT}",
                                 "--grid", "q1=0.1:0.1:1", "--grid", "q2=0:0:1"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "horizon" in result.stdout and "time constants" in result.stdout
    assert "sampled estimate, not a proof" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--grid", "q3=0:1:3"], "--grid q3: unknown coordinate 'q3' (coordinates: q1, q2)"),
        (["--grid", "q1=0:1:3", "--grid", "q1=0:1:3"], "--grid q1: 'q1' is given twice"),
        (["--kv", "-1"], "--kv: Kv is not positive definite: eigenvalues -1"),
        (["--kv", "1,2"], "--kv: Kv must be 1 x 1"),
        (["--kv", "x"], "--kv: entry 'x': unknown name 'x'"),
        (["--u-max", "-1"], "--u-max -1.0: expected a positive finite number"),
        (["--horizon", "0"], "--horizon 0.0: expected a positive time"),
        (["--p0", "q9=1"], "--p0 q9: unknown name 'q9'"),
    ],
)
def test_cli_region_input_errors_exit_2(args: list[str], message: str) -> None:
    result = runner.invoke(app, ["region", str(SYSTEMS / "pendubot.yaml"), "--gain", "k=3000", *args])
    assert result.exit_code == 2, result.output
    assert message in result.stderr
    assert "Traceback" not in result.output


def test_cli_region_png_without_matplotlib_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import builtins

    real = builtins.__import__

    def no_mpl(name: str, *a: object, **k: object) -> object:
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError(name)
        return real(name, *a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(builtins, "__import__", no_mpl)
    result = runner.invoke(app, ["region", str(SYSTEMS / "pendubot.yaml"), "--gain", "k=3000", "-o", str(tmp_path / "m.png")])
    assert result.exit_code == 2
    assert "pip install 'idapbc[plot]'" in result.stderr
