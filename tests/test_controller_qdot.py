"""The law for encoders: ``u_qdot(q, qdot)`` of the exports, and the header's bench lines (issue 21).

Independent figures:

* ``u_qdot(q, qdot) = u(q, M(q) qdot)`` with M(q) from tests/oracle.py (the file's M read with
  ``yaml.safe_load`` and lambdified there, never the export's own ``mass``), at seeded random
  points, for every systems/ design, corrected (the file's or the minimum-norm C) and not, in
  Python and in C (compiled with ``cc -std=c99 -Wall -Wextra -Werror`` when a compiler is
  present);
* closed on a plant written here in (q, qdot) form from Euler-Lagrange,
  ``d/dt(M qdot) - 1/2 d(qdot^T M qdot)/dq + grad V = G u`` (no momenta anywhere), the exported
  corrected ``u_qdot`` converges as ``u(q, p)`` does on the oracle's Hamiltonian plant, along
  the same trajectory;
* the header's K equals minus the central differences of the exported ``u_qdot`` at
  (q_d, 0) in (q, qdot): a second method, on the code a user runs;
* the header's units are the file's, and a file without ``units:`` says so.
"""

from __future__ import annotations

import ctypes
import re
from functools import cache
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import sympy as sp
from exported import CC, build_c, import_python
from oracle import build, correction, plant, plant_field
from scipy.integrate import solve_ivp

from idapbc_cli.analysis.check import load_system
from idapbc_cli.design.controller import ControllerCode, Lang, controller

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
FILES = sorted(SYSTEMS.glob("*.yaml"))
POINTS = 40


@cache
def _code(path: Path, corrected: bool, lang: Lang) -> ControllerCode:
    return controller(load_system(path), lang=lang, correct=corrected)


@cache
def _oracle_mass(path: Path):  # type: ignore[no-untyped-def]
    pl = plant(path)
    f = sp.lambdify([list(pl.q)], pl.M, "numpy")
    return lambda q: np.array(f(list(q)), dtype=float)


def _points(mod: ModuleType, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(mod.Q_D + rng.uniform(-0.3, 0.3, mod.N), rng.uniform(-1.0, 1.0, mod.N)) for _ in range(POINTS)]


def _close(a: np.ndarray, b: np.ndarray, scale: float) -> bool:
    return bool(np.max(np.abs(a - b)) <= 1e-12 * max(1.0, scale))


@pytest.mark.parametrize("corrected", [False, True], ids=["plain", "corrected"])
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_python_u_qdot_is_u_at_the_oracle_momenta(path: Path, corrected: bool, tmp_path: Path) -> None:
    mod = import_python(_code(path, corrected, Lang.PYTHON), tmp_path, f"qd_{path.stem}_{corrected}")
    assert mod.CORRECTED is corrected
    Mo = _oracle_mass(path)
    for q, qdot in _points(mod, 21):
        expect = mod.u(q, Mo(q) @ qdot)
        got = mod.u_qdot(q, qdot)
        assert got.shape == (mod.M,)
        assert _close(got, expect, float(np.abs(expect).max())), (q, qdot, got, expect)
        assert np.allclose(mod.mass(q), Mo(q), rtol=1e-14, atol=1e-14 * np.abs(Mo(q)).max())


@pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
@pytest.mark.parametrize("corrected", [False, True], ids=["plain", "corrected"])
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_c_u_qdot_is_u_at_the_oracle_momenta(path: Path, corrected: bool, tmp_path: Path) -> None:
    code = _code(path, corrected, Lang.C)
    lib = build_c(code, tmp_path)
    u_c, uq_c, mass_c = (getattr(lib, f"{code.name}_{f}") for f in ("u", "u_qdot", "mass"))
    for fn in (u_c, uq_c, mass_c):
        fn.restype = None
    mod = import_python(_code(path, corrected, Lang.PYTHON), tmp_path, f"qdc_{path.stem}_{corrected}")
    n, m = mod.N, mod.M
    D = ctypes.c_double
    Mo = _oracle_mass(path)
    for q, qdot in _points(mod, 22):
        p = Mo(q) @ qdot
        ref = (D * m)()
        u_c((D * n)(*q), (D * n)(*p), ref)
        out = (D * m)()
        uq_c((D * n)(*q), (D * n)(*qdot), out)
        expect = np.array(ref[:])
        assert _close(np.array(out[:]), expect, float(np.abs(expect).max())), (q, qdot)
        Mq = (D * (n * n))()
        mass_c((D * n)(*q), Mq)
        assert np.allclose(np.array(Mq[:]).reshape(n, n), Mo(q), rtol=1e-14, atol=1e-14 * np.abs(Mo(q)).max())


# ----------------------------------------------------------------------------- closed loop in (q, qdot)

OFFSET = 0.05  # inside every law's domain and local basin (tests/test_corrected_export_converges.py)
CONVERGING = ["pendubot", "acrobot", "cart_pole", "inertia_wheel", "ball_beam", "vtol"]  # cable robot: marginal


def _lagrange_plant(path: Path):  # type: ignore[no-untyped-def]
    """x = (q, qdot): M qddot = G u - grad V - (dM/dt) qdot + 1/2 d(qdot^T M qdot)/dq."""
    pl = plant(path)
    q = list(pl.q)
    n = len(q)
    v = sp.Matrix(sp.symbols(f"v0:{n}"))
    T2 = (v.T * pl.M * v)[0, 0]
    Mdot_v = sp.Matrix([sum(sp.diff(pl.M[i, j], q[k]) * v[k] * v[j] for j in range(n) for k in range(n)) for i in range(n)])
    rhs = sp.Matrix([sp.diff(T2, x) / 2 - sp.diff(pl.V, x) for x in q]) - Mdot_v
    f = sp.lambdify([q, list(v)], [pl.M, rhs, pl.G], "numpy")

    def field(x: np.ndarray, u_of) -> np.ndarray:  # type: ignore[no-untyped-def]
        qq, vv = x[:n], x[n:]
        M, r, G = (np.array(a, dtype=float) for a in f(list(qq), list(vv)))
        acc = np.linalg.solve(M, r.reshape(n) + G.reshape(n, -1) @ u_of(qq, vv))
        return np.concatenate([vv, acc])

    return field, n


@pytest.mark.parametrize("name", CONVERGING)
def test_u_qdot_closed_on_a_lagrangian_plant_converges_as_u_does(name: str, tmp_path: Path) -> None:
    path = SYSTEMS / f"{name}.yaml"
    mod = import_python(_code(path, True, Lang.PYTHON), tmp_path, f"cl_{name}")
    assert mod.VERDICT == "pass"
    field, n = _lagrange_plant(path)
    o = build(path)
    c = correction(o)
    o.Kv = sp.Matrix(np.asarray(mod.KV).tolist()).applyfunc(sp.Rational)
    sigma = -o.linearize({g: sp.Rational(v) for g, v in mod.GAINS.items()}, c.C).max_re
    assert sigma > 0
    horizon = 7.0 / sigma
    x0 = np.concatenate([mod.Q_D + OFFSET * np.array([1.0, -1.0, 1.0][:n]), np.zeros(n)])
    opts = {"method": "DOP853", "rtol": 1e-9, "atol": 1e-11, "dense_output": True}
    sol = solve_ivp(lambda t, x: field(x, mod.u_qdot), (0.0, horizon), x0, **opts)  # type: ignore[arg-type]
    assert sol.status == 0 and np.isfinite(sol.y).all()
    # converges: the error at the end is below 1 % of its peak on the way (as for u(q, p))
    dev = sol.y - np.concatenate([mod.Q_D, np.zeros(n)])[:, None]
    assert np.abs(dev[:n, -1]).max() <= 1e-2 * np.abs(dev[:n]).max()
    assert np.abs(dev[n:, -1]).max() <= 1e-2 * max(np.abs(dev[n:]).max(), 1e-12)
    # and along the trajectory of u(q, p) on the oracle's Hamiltonian plant, p = M(q) qdot
    pf = plant_field(path)
    Mo = _oracle_mass(path)
    y0 = np.concatenate([x0[:n], Mo(x0[:n]) @ x0[n:]])
    ham = solve_ivp(lambda t, y: pf.rhs(y, mod.u(y[:n], y[n:])), (0.0, horizon), y0, **opts)  # type: ignore[arg-type]
    assert ham.status == 0
    ts = np.linspace(0.0, min(horizon, 10.0), 41)
    a, b = sol.sol(ts), ham.sol(ts)
    assert np.max(np.abs(a[:n] - b[:n])) <= 1e-6 * OFFSET


# ----------------------------------------------------------------------------- header


def _header(code: ControllerCode) -> str:
    """The header comment of a Python export, unwrapped to one line per entry."""
    lines = []
    for line in code.source.splitlines()[1:]:
        if not line.startswith("#"):
            break
        body = line[2:]
        if body.startswith("    ") and lines:
            lines[-1] += " " + body.strip()
        else:
            lines.append(body)
    return "\n".join(lines)


@pytest.mark.parametrize("name", ["pendubot", "cart_pole", "vtol"])
def test_header_k_is_minus_the_derivative_of_the_exported_u_qdot(name: str, tmp_path: Path) -> None:
    code = _code(SYSTEMS / f"{name}.yaml", True, Lang.PYTHON)
    mod = import_python(code, tmp_path, f"hk_{name}")
    text = _header(code)
    found = re.search(r"x = \(q, qdot\): K = (.*?) \(\|K\|", text)
    assert found is not None, text
    rows = [[float(x) for x in r.strip(" []").split(",")] for r in found.group(1).split(";")]
    n = mod.N
    x0 = np.concatenate([mod.Q_D, np.zeros(n)])
    h = 1e-6

    def u_at(x: np.ndarray) -> np.ndarray:
        return mod.u_qdot(x[:n], x[n:])

    fd = -np.array([(u_at(x0 + h * e) - u_at(x0 - h * e)) / (2 * h) for e in np.eye(2 * n)]).T
    # the header prints 4 significant digits
    assert np.allclose(np.array(rows), fd, rtol=5e-4, atol=5e-4 * np.abs(fd).max())


def test_header_states_the_files_units_or_that_there_are_none(tmp_path: Path) -> None:
    text = _header(_code(SYSTEMS / "cart_pole.yaml", True, Lang.PYTHON))
    assert "units (from the file): q1 [rad], q2 [m]; time [s]; inputs: u1 [1/(m*s^2)]" in text
    assert "units note: normalised model (acosta2005)" in text
    assert re.search(r"peak \|u - u\*\| per initial offset \(linearized loop from rest, over [0-9.]+ s\): "
                     r"[0-9.]+ 1/\(m\*s\^2\) per rad of q1, [0-9.]+ 1/\(m\*s\^2\) per m of q2", text), text
    text = _header(_code(SYSTEMS / "cable_robot.yaml", False, Lang.PYTHON))
    assert "units: the file states no units (no units: key)" in text
    # the cable robot's loop is marginal: no peak over t >= 0 is promised
    assert (
        "peak |u - u*| per initial offset: none (the linearized loop does not decay, sigma <= 0,"
        " or its response leaves float64's range)" in text
    )


def test_an_exactly_marginal_loop_promises_no_peak_although_its_float_matrix_rounds_hurwitz() -> None:
    """tests/data/marginal_rounding.yaml: A_cl's characteristic polynomial is
    (s^2 + s + k)(s^2 + 1/3) by hand, +-i/sqrt(3) on the axis, but the rotated float A_cl
    has max Re = -3.9e-17.  The header's effort is check's (decided at 50 digits): none.
    It once re-assembled the loop in floats and promised a peak over 7.59e+16 time units."""
    code = controller(load_system(ROOT / "tests" / "data" / "marginal_rounding.yaml"), lang=Lang.PYTHON)
    text = _header(code)
    assert (
        "peak |u - u*| per initial offset: none (the linearized loop does not decay, sigma <= 0,"
        " or its response leaves float64's range)" in text
    ), text
    assert "linear feedback at q_d: u ~ u* - K (x - x_d)" in text  # K is still given


def test_header_of_a_model_that_fails_its_checks_has_no_k_and_no_crash(tmp_path: Path) -> None:
    # The fuzz campaign's case (tests/test_fuzz.py, seed 20261221): m = 0 makes M singular;
    # the bench lines once formed K anyway and the export exited 4 (NonInvertibleMatrixError).
    from typer.testing import CliRunner

    from idapbc_cli.cli import app

    out = tmp_path / "law.c"
    args = ["controller", str(SYSTEMS / "cable_robot.yaml"), "--lang", "c", "--gain", "k1=1000000000000",
            "--gain", "k2=1000000000000", "--set", "m=0", "--allow-fail", "-o", str(out)]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "linear feedback at q_d: not available (model check 'M_pd' failed)" in out.read_text()
