"""The exported corrected law, closed on an independent plant, converges to q_d (issue 18).

For every systems/ design (a correction exists for each: n - m = 1, or J already symmetric),
``idapbc controller FILE --correct --lang python -o X.py`` is run and X.py is imported: this
is the law a user deploys, not simulate's field. The plant is written here, not taken from
idapbc_cli: tests/oracle.py reads M(q), V(q), G(q) from the YAML with ``yaml.safe_load`` and
builds the Hamiltonian plant q' = M^-1 p, p' = -grad_q H + G u with sympy (and, separately,
the law (3) minus C (q - q_d), to which the export is compared point by point). scipy integrates
the loop from offsets of 0.05 and 0.3 rad, for a horizon of 7 time constants 1/sigma, with
sigma = -max Re of the corrected A_cl at the exported gains computed by the oracle (so the
linear part of the error shrinks by e^-7 ~ 1e-3).

The offsets stay inside each law's domain (Pendubot |q2| < pi/2, cart-pole |q1| < acos(4/5),
VTOL |q3| < acos(3/5)) and inside the local basin found by integration. Two findings:

* Acrobot: at its default (probe) gain k = 2101.3 the loop converges from 0.2 and 0.25 rad
  in q2 and from 0.05 and 0.1 rad in q1, but not from 0.3 rad in q2 (it leaves at t ~ 7 s)
  nor from 0.15 rad in q1 (t ~ 3 s); Kv = 10 or k = 1200 do not enlarge the basin. The
  linear energy W = 1/2 nu^T M_d nu + 1/2 dq^T (k alpha + beta_C) dq explains it: W never
  grows, but lambda_min(k alpha + beta_C) = 0.437 against (k alpha + beta_C)_11 = 1173, so an
  offset of 0.05 rad in q1 already allows excursions up to 2.6 rad (1.33 rad observed), far
  outside the linear regime. The acrobot's offsets are therefore 0.2 rad in q2 and 0.05 rad.
* Cable robot: C = 0 and the corrected loop is marginal, as docs/method.md says: in-plane
  offsets converge, the out-of-plane swing z is undamped at q_d and does not converge.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import sympy as sp
from oracle import build, correction, law, plant_field
from scipy.integrate import solve_ivp
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
runner = CliRunner()

# Offsets dq0 per design: one of 0.3 rad (0.2 for the acrobot) and one of 0.05 rad on every coordinate.
OFFSETS: dict[str, list[list[float]]] = {
    "pendubot": [[0.3, 0.0], [0.05, -0.05]],
    "acrobot": [[0.0, 0.2], [0.05, -0.05]],  # not 0.3: see the module docstring
    "cart_pole": [[0.3, 0.0], [-0.05, 0.05]],
    "inertia_wheel": [[0.3, 0.0], [0.05, -0.05]],
    "ball_beam": [[0.3, 0.0], [0.05, -0.05]],
    "vtol": [[0.0, 0.0, 0.3], [0.05, -0.05, 0.05]],
    "cable_robot": [[0.3, 0.0, 0.0], [0.05, -0.05, 0.0]],  # in the cable plane (z = 0)
}
NAMES = sorted(OFFSETS)


def export(path: Path, out: Path, *extra: str, correct: bool = True) -> ModuleType:
    """Run ``idapbc controller PATH --correct --lang python -o OUT`` and import OUT."""
    flag = ["--correct"] if correct else []
    res = runner.invoke(app, ["controller", str(path), *flag, "--lang", "python", "-o", str(out), *extra])
    assert res.exit_code == 0, res.stdout + res.stderr
    spec = importlib.util.spec_from_file_location(out.stem, out)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules.pop(out.stem, None)
    spec.loader.exec_module(mod)
    return mod


def closed_loop(mod: ModuleType, path: Path):  # type: ignore[no-untyped-def]
    pf = plant_field(path)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        return pf.rhs(x, mod.u(x[: pf.n], x[pf.n :]))

    return pf, rhs


def decay_rate(mod: ModuleType, path: Path) -> float:
    """sigma = -max Re of the oracle's corrected A_cl at the exported gains and Kv."""
    o = build(path)
    c = correction(o)
    assert c.exists and c.C is not None
    # The law runs the oracle's minimum-norm C.
    assert np.asarray(mod.C) == pytest.approx(np.array(c.C.evalf(20).tolist(), dtype=float), rel=1e-15, abs=0)
    o.Kv = sp.Matrix(np.asarray(mod.KV).tolist()).applyfunc(sp.Rational)  # the exact floats
    gains = {g: sp.Rational(v) for g, v in mod.GAINS.items()}
    lin = o.linearize(gains, c.C)
    return -lin.max_re


@pytest.fixture(scope="module")
def laws(tmp_path_factory: pytest.TempPathFactory) -> dict[str, ModuleType]:
    out = tmp_path_factory.mktemp("laws")
    return {name: export(SYSTEMS / f"{name}.yaml", out / f"law_{name}.py") for name in NAMES}


@pytest.mark.parametrize("name", NAMES)
def test_exported_corrected_law_converges_on_the_independent_plant(name: str, laws: dict[str, ModuleType]) -> None:
    path = SYSTEMS / f"{name}.yaml"
    mod = laws[name]
    assert mod.CORRECTED is True and mod.VERDICT == "pass"
    pf, rhs = closed_loop(mod, path)
    x_eq = np.concatenate([pf.qd, np.zeros(pf.n)])
    assert np.abs(rhs(0.0, x_eq)).max() <= 1e-9  # q_d is an equilibrium of the loop
    sigma = decay_rate(mod, path)
    if name == "cable_robot":
        sigma = 0.5  # marginal (out-of-plane swing); the in-plane modes decay at >= 0.5
    assert sigma > 0
    horizon = 7.0 / sigma
    for dq0 in OFFSETS[name]:
        x0 = x_eq.copy()
        x0[: pf.n] += dq0
        sol = solve_ivp(rhs, (0.0, horizon), x0, method="DOP853", rtol=1e-6, atol=1e-8)
        assert sol.status == 0 and np.isfinite(sol.y).all(), (name, dq0, sol.message)
        # The error at the end is below 1 % of its peak on the way, in q and in p (the peak
        # exceeds the offset where a transient is large: the inertia wheel's disk turns ~9 rad).
        dev = sol.y - x_eq[:, None]
        err = dev[:, -1]
        assert np.abs(err[: pf.n]).max() <= 1e-2 * np.abs(dev[: pf.n]).max(), (name, dq0, err)
        assert np.abs(err[pf.n :]).max() <= 1e-2 * np.abs(dev[pf.n :]).max(), (name, dq0, err)


@pytest.mark.parametrize("name", NAMES)
def test_exported_law_is_law_3_written_independently(name: str, laws: dict[str, ModuleType]) -> None:
    # The oracle writes (3) minus C (q - q_d) from the file with sympy (its own C, the exported
    # gains): the law integrated above is that law, to rounding, at seeded points near q_d.
    path = SYSTEMS / f"{name}.yaml"
    mod = laws[name]
    c = correction(build(path))
    u = law(path, {g: sp.Rational(v) for g, v in mod.GAINS.items()}, c.C)
    rng = np.random.default_rng(18)
    for _ in range(12):
        q = mod.Q_D + rng.uniform(-0.3, 0.3, mod.N)
        p = rng.uniform(-1.0, 1.0, mod.N)
        expect = u(q, p)
        assert mod.u(q, p) == pytest.approx(expect, rel=1e-11, abs=1e-11 * max(1.0, np.abs(expect).max()))


def test_cable_robot_out_of_plane_swing_is_not_damped(laws: dict[str, ModuleType]) -> None:
    # docs/method.md: the z-components of G vanish at z = 0, so the corrected (C = 0) loop is
    # only marginal. At q_d the z-mode is decoupled and undamped (M = m I, beta_zz = m g/|y_d|,
    # no alpha or damping acts on z): its amplitude stays 0.05 in the linearization, and the
    # damping that appears at higher order in z only lowers it, slowly.
    path = SYSTEMS / "cable_robot.yaml"
    pf, rhs = closed_loop(laws["cable_robot"], path)
    x0 = np.concatenate([pf.qd, np.zeros(pf.n)])
    x0[2] = 0.05
    sol = solve_ivp(rhs, (0.0, 20.0), x0, method="DOP853", rtol=1e-8, atol=1e-10, dense_output=True)
    assert sol.status == 0
    tail = sol.sol(np.linspace(15.0, 20.0, 400))
    assert 0.5 * 0.05 < np.abs(tail[2]).max() <= 0.05 * (1 + 1e-3)


def test_the_same_export_without_correction_diverges(tmp_path: Path, laws: dict[str, ModuleType]) -> None:
    # The criterion above can fail: the Pendubot's law at the same gain k = 2 * 36855/53 but
    # without C (uncorrected max Re = +4.04 there, docs/method.md) leaves q_d from 0.05 rad.
    path = SYSTEMS / "pendubot.yaml"
    k = laws["pendubot"].GAINS["k"]
    plain = export(path, tmp_path / "plain_pendubot.py", "--gain", f"k={k!r}", "--allow-fail", correct=False)
    assert plain.CORRECTED is False and not np.any(plain.C)
    pf, rhs = closed_loop(plain, path)

    def away(t: float, x: np.ndarray) -> float:
        return 1.0 - float(np.abs(x[: pf.n]).max())

    away.terminal = True  # type: ignore[attr-defined]
    x0 = np.array([0.05, -0.05, 0.0, 0.0])
    sol = solve_ivp(rhs, (0.0, 10.0), x0, method="DOP853", rtol=1e-6, atol=1e-8, events=away)
    assert sol.status == 1  # left the 1 rad box
