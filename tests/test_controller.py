"""`idapbc controller`: the exported code is the law that `simulate` integrates.

The reference is :meth:`idapbc_cli.analysis.simulate.ClosedLoopField.evaluate` (lambdified
model terms, numpy solves and inverses).  The generated Python module is written
to a file and imported; the generated C is compiled with ``cc -std=c99 -Wall
-Wextra -Werror`` and called through ctypes.  Each must agree with the other
path at 200 seeded random points near (q_d, 0), with and without a seeded
random correction C, to 1e-12 relative.
"""

from __future__ import annotations

import ast
import ctypes
import hashlib
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from exported import CC, build_c, import_python
from scipy.integrate import solve_ivp
from typer.testing import CliRunner, Result

from idapbc_cli import __version__
from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
from idapbc_cli.analysis.closed_loop import Stability
from idapbc_cli.analysis.simulate import ClosedLoopField, compile_field
from idapbc_cli.cli import app
from idapbc_cli.design.controller import (
    ControllerCode,
    Lang,
    c_identifier,
    default_gains,
    generate_controller,
)
from idapbc_cli.model.system import System

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
FILES = sorted(SYSTEMS.glob("*.yaml"))
POINTS = 200
REL = 1e-12


def invoke(*args: str | Path) -> Result:
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    return result


@cache
def _system(path: Path) -> System:
    return load_system(path)


@cache
def _gains(path: Path) -> tuple[tuple[str, float], ...]:
    return tuple(default_gains(_system(path), {}).items())


def _correction(system: System, seed: int = 11) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(system.m, system.n))


@cache
def _code(path: Path, corrected: bool, lang: Lang) -> ControllerCode:
    s = _system(path)
    C = _correction(s) if corrected else None
    return generate_controller(s, dict(_gains(path)), correction=C, lang=lang)


def _points(field: ClosedLoopField, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    n = field.n
    return [(field.qd + rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n)) for _ in range(POINTS)]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def _field(path: Path, corrected: bool) -> ClosedLoopField:
    s = _system(path)
    return compile_field(s, dict(_gains(path)), correction=_correction(s) if corrected else None)


@pytest.mark.parametrize("corrected", [False, True], ids=["plain", "corrected"])
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_python_export_equals_simulate_law(path: Path, corrected: bool, tmp_path: Path) -> None:
    code = _code(path, corrected, Lang.PYTHON)
    assert "sympy" not in code.source and "linalg.inv" not in code.source
    tree = ast.parse(code.source)
    imported = {a.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    assert imported == {"numpy"}  # no dependency beyond numpy (issue 12)
    mod = import_python(code, tmp_path, f"{path.stem}_law")
    field = _field(path, corrected)
    worst = max(_rel(mod.u(q, p), field.evaluate(np.concatenate([q, p]))[1]) for q, p in _points(field, 1))
    assert worst <= REL
    assert mod.CORRECTED is corrected and mod.SYSTEM == _system(path).name
    assert mod.GAINS == dict(_gains(path))
    if corrected:
        assert np.array_equal(mod.C, _correction(_system(path)))
    else:
        assert not np.any(mod.C)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_python_export_equals_the_law_from_finite_differences_of_h_and_hd(path: Path, tmp_path: Path) -> None:
    # A second figure, not simulate's: (3) assembled here from H and H_d, whose
    # q-gradients are central differences (so the kinetic-shaping terms dM/dq and
    # dM_d/dq are not differentiated symbolically anywhere in this test):
    #   u = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p) - Kv G^T M_d^-1 p.
    s = _system(path)
    pv = s.param_values
    mod = import_python(_code(path, False, Lang.PYTHON), tmp_path, f"{path.stem}_fd")

    def lam(e: sp.Basic) -> object:
        return sp.lambdify(s.q, e.xreplace(pv), modules="numpy")

    M_f, V_f, G_f = lam(s.M), lam(s.V), lam(s.G)
    Md_f = lam(s.Md) if s.Md is not None else None
    Mdi_f = lam(s.Md_inv) if s.Md_inv is not None else None
    z_f = [lam(inv.expr) for inv in s.invariants]
    J2_f = sp.lambdify([*s.q, *s.p], s.J2.xreplace(pv), modules="numpy") if s.J2 is not None else None
    qd = np.array([float(sp.N(v.xreplace(pv), 30)) for v in s.qd])
    gains = dict(_gains(path))
    K = [gains[inv.gain] for inv in s.invariants]
    z_star = [float(f(*qd)) for f in z_f]  # type: ignore[operator]
    Kv = np.eye(s.m) if s.Kv is None else np.array(s.Kv.xreplace(pv).evalf(30).tolist(), dtype=float)

    def arr(f: object, *x: float) -> np.ndarray:
        return np.array(f(*x), dtype=float)  # type: ignore[operator]

    def Md_inv(q: np.ndarray) -> np.ndarray:
        return arr(Mdi_f, *q) if Mdi_f is not None else np.linalg.inv(arr(Md_f, *q))

    def H(q: np.ndarray, p: np.ndarray) -> float:
        return float(0.5 * p @ np.linalg.solve(arr(M_f, *q), p) + arr(V_f, *q))

    def Hd(q: np.ndarray, p: np.ndarray) -> float:
        shaped = sum(k / 2 * (float(arr(f, *q)) - zs) ** 2 for k, f, zs in zip(K, z_f, z_star, strict=True))
        return float(0.5 * p @ Md_inv(q) @ p + shaped)

    def grad_q(f: object, q: np.ndarray, p: np.ndarray, h: float = 1e-6) -> np.ndarray:
        return np.array([(f(q + h * e, p) - f(q - h * e, p)) / (2 * h) for e in np.eye(len(q))])  # type: ignore[operator]

    rng = np.random.default_rng(17)
    for _ in range(20):
        q = qd + rng.uniform(-0.2, 0.2, s.n)
        p = rng.uniform(-0.2, 0.2, s.n)
        G, Mdi = arr(G_f, *q).reshape(s.n, s.m), Md_inv(q)
        rhs = grad_q(H, q, p) - np.linalg.solve(Mdi, np.linalg.solve(arr(M_f, *q), grad_q(Hd, q, p)))
        if J2_f is not None:
            rhs = rhs + arr(J2_f, *q, *p) @ Mdi @ p
        u = np.linalg.lstsq(G, rhs, rcond=None)[0] - Kv @ G.T @ Mdi @ p
        assert _rel(mod.u(q, p), u) <= 1e-7  # central differences reach ~1e-8 here


def test_cable_robot_law_equals_the_hand_written_law(tmp_path: Path) -> None:
    # An independent figure, not simulate's law: the cable robot of IV.A written out by
    # hand from systems/cable_robot.yaml (m = 1, g = 9.81, b = 2, q_d = (1, -1, 0),
    # k1 = k2 = 10, Kv = I).  M_d = M is constant, so the kinetic terms of (3) cancel and
    # u = (G^T G)^-1 G^T (grad V - grad V_dh) - G^T p, the first term a least-squares solve.
    mod = import_python(_code(SYSTEMS / "cable_robot.yaml", False, Lang.PYTHON), tmp_path, "cable_hand")
    m, g, b, k1, k2, y_d = 1.0, 9.81, 2.0, 10.0, 10.0, -1.0
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = np.array([1.0, -1.0, 0.0]) + rng.uniform(-0.2, 0.2, 3)
        p = rng.uniform(-0.2, 0.2, 3)
        x, y, z = q
        G = np.column_stack([q / np.linalg.norm(q), (q - [b, 0, 0]) / np.linalg.norm(q - [b, 0, 0])])
        r = y**2 + z**2 - y_d**2
        grad_V = np.array([0.0, m * g, 0.0])
        grad_Vd = np.array([k1 * (x - 1.0), 2 * k2 * r * y, 2 * k2 * r * z])
        u = np.linalg.lstsq(G, grad_V - grad_Vd, rcond=None)[0] - G.T @ p / m
        assert _rel(mod.u(q, p), u) <= 1e-12
    # At (q_d, 0) the law only holds the weight: u1 = u2 = -m g / sqrt(2).
    assert mod.u(np.array([1.0, -1.0, 0.0]), np.zeros(3)) == pytest.approx([-g / np.sqrt(2)] * 2, rel=1e-14)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_correction_is_minus_c_times_offset(path: Path, tmp_path: Path) -> None:
    # Two exports, one with C: their difference is -C (q - q_d) at every point.
    plain = import_python(_code(path, False, Lang.PYTHON), tmp_path, f"{path.stem}_plain")
    corr = import_python(_code(path, True, Lang.PYTHON), tmp_path, f"{path.stem}_corr")
    C = _correction(_system(path))
    for q, p in _points(_field(path, False), 2)[:20]:
        diff = corr.u(q, p) - plain.u(q, p)
        expect = -C @ (q - plain.Q_D)
        assert np.allclose(diff, expect, rtol=1e-9, atol=1e-12 * np.max(np.abs(plain.u(q, p))))


@pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
@pytest.mark.parametrize("corrected", [False, True], ids=["plain", "corrected"])
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_c_export_compiles_and_equals_python(path: Path, corrected: bool, tmp_path: Path) -> None:
    code = _code(path, corrected, Lang.C)
    assert "#include <math.h>" in code.source and "malloc" not in code.source
    assert [line for line in code.source.splitlines() if line.startswith("#include")] == ["#include <math.h>"]
    lib = build_c(code, tmp_path)
    fn = getattr(lib, f"{code.name}_u")
    fn.restype = None
    mod = import_python(_code(path, corrected, Lang.PYTHON), tmp_path, f"{path.stem}_py")
    s = _system(path)
    D = ctypes.c_double
    worst = 0.0
    for q, p in _points(_field(path, corrected), 3):
        out = (D * s.m)()
        fn((D * s.n)(*q), (D * s.n)(*p), out)
        worst = max(worst, _rel(np.array(out[:]), mod.u(q, p)))
    assert worst <= REL
    # The constants are exported with the function.
    K = (D * len(s.invariants)).in_dll(lib, f"{code.name}_K")
    assert list(K) == [dict(_gains(path))[inv.gain] for inv in s.invariants]


def _plant_rhs(field: ClosedLoopField, law: object) -> object:
    """The plant (1) with the exported law in place of the internal one."""

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        n = field.n
        q, p = x[:n], x[n:]
        P = {k: v[0] for k, v in field._parts(q[None]).items()}  # the blocks at one state (a stack of one)
        a = np.linalg.solve(P["Mq"], p)
        dH = np.array([-0.5 * a @ P["dM"][j] @ a for j in range(n)]) + P["gradV"]
        return np.concatenate([a, -dH + P["G"] @ law.u(q, p)])  # type: ignore[attr-defined]

    return rhs


@pytest.mark.parametrize("corrected", [False, True], ids=["plain", "corrected"])
@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_closed_loop_with_exported_law_follows_the_same_trajectory(path: Path, corrected: bool, tmp_path: Path) -> None:
    mod = import_python(_code(path, corrected, Lang.PYTHON), tmp_path, f"{path.stem}_sim")
    field = _field(path, corrected)
    x0 = np.concatenate([field.qd + 0.02, np.full(field.n, 0.01)])
    t = np.linspace(0.0, 1.0, 51)
    opts = {"method": "LSODA", "t_eval": t, "rtol": 1e-10, "atol": 1e-12}
    ref = solve_ivp(field.rhs, (0.0, 1.0), x0, **opts)  # type: ignore[arg-type]
    exp = solve_ivp(_plant_rhs(field, mod), (0.0, 1.0), x0, **opts)  # type: ignore[arg-type]
    assert ref.success and exp.success
    moved = np.max(np.abs(ref.y - x0[:, None]))
    assert moved > 1e-3  # the states do move: the comparison is not of constants
    assert np.max(np.abs(exp.y - ref.y)) <= 1e-7 * np.max(np.abs(ref.y))


def test_kv_is_folded_in(tmp_path: Path) -> None:
    path = SYSTEMS / "vtol.yaml"
    s = _system(path)
    Kv = np.array([[2.0, 0.5], [0.5, 3.0]])
    code = generate_controller(s, dict(_gains(path)), Kv=Kv)
    mod = import_python(code, tmp_path, "vtol_kv")
    field = compile_field(s, dict(_gains(path)), Kv)
    for q, p in _points(field, 4)[:50]:
        assert _rel(mod.u(q, p), field.evaluate(np.concatenate([q, p]))[1]) <= REL
    assert "# Kv: [[2.0, 0.5], [0.5, 3.0]]" in code.source.splitlines()


def _fd_max_real(field: ClosedLoopField, h: float = 1e-6) -> float:
    n2 = 2 * field.n
    x0 = np.concatenate([field.qd, np.zeros(field.n)])
    J = np.zeros((n2, n2))
    for i in range(n2):
        e = np.zeros(n2)
        e[i] = h
        J[:, i] = (field.rhs(0.0, x0 + e) - field.rhs(0.0, x0 - e)) / (2 * h)
    return float(np.max(np.linalg.eigvals(J).real))


def test_corrected_verdict_is_the_corrected_linearization(tmp_path: Path) -> None:
    # The paper's Pendubot (g = 10) with the min-norm correction C = [1300/53, -2340/53]
    # (docs/method.md, "The exactness correction") at k = 2 * 36855/53 (twice the
    # corrected bound), Kv = 1.
    path = SYSTEMS / "pendubot.yaml"
    s = _system(path)
    C = sp.Matrix([[sp.Rational(1300, 53), sp.Rational(-2340, 53)]])
    k = 2 * 36855 / 53
    code = generate_controller(s, {"k": k}, correction=C)
    v = code.verdict
    assert v.corrected is not None and v.corrected.stability is Stability.HURWITZ
    assert v.verdict.value == "pass" and v.check_verdict.value == "fail" and code.exportable
    Cf = np.array(C.evalf(30).tolist(), dtype=float)
    # Second method: eigenvalues of a finite-difference Jacobian of simulate's corrected field.
    assert v.corrected.max_real_part == pytest.approx(_fd_max_real(compile_field(s, {"k": k}, correction=Cf)), rel=1e-5)
    assert v.corrected.max_real_part < 0 < _fd_max_real(compile_field(s, {"k": k}))
    lines = code.source.splitlines()
    assert f"# corrected: yes, u_C = u - C (q - q_d) with C = [[{float(Cf[0, 0])!r}, {float(Cf[0, 1])!r}]]" in lines
    head = _unwrapped_header(code.source, "#")
    assert head[8] == (
        "corrected law at these gains: pass: with u_C = u - C (q - q_d), condition (8) with beta_C"
        " holds for k > 695.377; the corrected linearization is hurwitz at the given gains (max Re = -0.0979),"
        " but zeta_min 0.03"  # zeta_min = 0.030 (issue 19): the low-damping caveat
    )


# ---------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------


def _reason(path: Path) -> str:
    gains = {g: repr(v) for g, v in _gains(path)}
    return check_system(_system(path), CheckOptions(gains=gains)).reason


def _unwrapped_header(text: str, marker: str) -> list[str]:
    """The opening comment, continuation lines joined back to their line."""
    out: list[str] = []
    lines = text.splitlines()
    for line in lines[1:] if lines[0] in ("/*", "# -*- coding: utf-8 -*-") else lines:
        if not line.startswith(marker):
            break
        body = line[len(marker) :].strip()
        if line.startswith(marker + "    ") and out:
            out[-1] += " " + body
        else:
            out.append(body)
    return out


def test_cli_refuses_a_failing_law_without_allow_fail(tmp_path: Path) -> None:
    path = SYSTEMS / "pendubot.yaml"
    out = tmp_path / "law.py"
    (gain, value), = _gains(path)
    r = invoke("controller", path, "--lang", "python", "-o", out)
    assert r.exit_code == 1
    assert r.stderr.splitlines() == [
        f"{path}: refusing to export the law at {gain} = {value:.6g}: its verdict is fail: {_reason(path)}",
        "give --allow-fail to export it anyway",
    ]
    assert not out.exists() and r.stdout == ""


def test_cli_allow_fail_writes_the_header(tmp_path: Path) -> None:
    path = SYSTEMS / "pendubot.yaml"
    out = tmp_path / "law.py"
    (gain, value), = _gains(path)
    r = invoke("controller", path, "--lang", "python", "-o", out, "--allow-fail")
    assert r.exit_code == 0, r.output
    head = _unwrapped_header(out.read_text(), "#")
    assert head == [
        "idapbc controller: the IDA-PBC control law u(q, p), (3) with V_d = V_dh",
        "system: pendubot",
        f"file: {path}",
        f"sha256: {hashlib.sha256(path.read_bytes()).hexdigest()}",
        f"gains: {gain} = {value!r}",
        "Kv: [[1.0]]",
        "corrected: no",
        f"check at these gains: fail: {_reason(path)}",
        # the bench lines (tests/test_controller_qdot.py checks K against the exported law)
        "units (from the file): q1 [rad], q2 [rad]; time [not stated]; inputs: not stated",
        "units note: q1, q2 are angles; the file states no unit of time or of the torque u"
        " (c1..c5 and g are the paper's numbers, g = 10)",
        head[10],
        # unstable at the probe (max Re = +0.0846): no peak is promised
        "peak |u - u*| per initial offset: none (the linearized loop does not decay, sigma <= 0,"
        " or its response leaves float64's range)",
        # the law's domain: |q2| < pi/2, the sec q2 of the invariant (systems/pendubot.yaml)
        "law's domain (the box around q_d in which u is defined): -pi/2 (-1.5708) < q2 < pi/2 (1.5708)",
        *[line for line in head if line.startswith("law's domain, q2 ")],
        *[line for line in head if line.startswith("law's domain found along each axis")],
        "outside the law's domain: u(q, p) raises OutsideDomainError (a ValueError), also where its value is not finite",
        f"generated by idapbc {__version__} (idapbc controller --lang python); do not edit",
    ]
    sides = [line for line in head if line.startswith("law's domain, q2 ")]
    assert [line.split(": ")[1] for line in sides] == ["-pi/2", "pi/2"]
    assert all("sec pole of z_1: cos(q2) = 0" in line for line in sides)
    assert head[10].startswith("linear feedback at q_d: u ~ u* - K (x - x_d), x = (q, qdot): K = [")
    assert "although its verdict is fail (--allow-fail)" in r.stderr


def test_cli_passing_law_needs_no_flag_and_c_writes_its_header(tmp_path: Path) -> None:
    path = SYSTEMS / "cable_robot.yaml"
    out = tmp_path / "cable.c"
    r = invoke("controller", path, "--lang", "c", "-o", out)
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines() == [f"wrote {out} and {out.with_suffix('.h')}"]
    for f in (out, out.with_suffix(".h")):
        head = _unwrapped_header(f.read_text(), " *")
        assert f"sha256: {hashlib.sha256(path.read_bytes()).hexdigest()}" in head
        assert "gains: k1 = 10.0, k2 = 10.0" in head and "corrected: no" in head
        assert f"check at these gains: pass: {_reason(path)}" in head
    # the law returns a status (0 inside the law's domain); the cable robot's law needs y < 0
    # (at y = 0, x = 1, z = 0 both cables are horizontal and G^T G is singular; tests/test_domain.py)
    assert "int cable_robot_u(const double q[3], const double p[3], double u[2]);" in out.with_suffix(".h").read_text()
    assert "const double cable_robot_domain_lo[3] = {-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};" in out.read_text()
    assert "const double cable_robot_domain_hi[3] = {HUGE_VAL, 0.0, HUGE_VAL};" in out.read_text()


def test_cli_latex_and_kv(tmp_path: Path) -> None:
    path = SYSTEMS / "cable_robot.yaml"
    r = invoke("controller", path, "--lang", "latex", "--kv", "2")
    assert r.exit_code == 0, r.output
    head = _unwrapped_header(r.stdout, "%")
    assert "Kv: [[2.0, 0.0], [0.0, 2.0]]" in head
    assert "\\begin{align}" in r.stdout and "\\end{align}" in r.stdout
    assert "C\\,(q - q_d)" not in r.stdout  # not corrected
    # The verdict is check's at Kv = 2 I.
    import dataclasses

    s2 = dataclasses.replace(_system(path), Kv=sp.Matrix([[2, 0], [0, 2]]))
    reason = check_system(s2, CheckOptions(gains={"k1": "10", "k2": "10"})).reason
    assert any(line.endswith(reason) for line in head)


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (["--lang", "rust"], "--lang 'rust': expected python, c or latex"),
        (["--kv", "nan", "--allow-fail"], "--kv: expected finite numbers, found nan"),
        (["--gain", "kk=1"], "--gain kk: unknown gain 'kk' (gains of pendubot: k)"),
        (["--lang", "c", "-o", "law.h"], "-o law.h: name the C file (e.g. law.c); its header is written beside it"),
        (["--name", "1x", "--allow-fail"], "--name '1x': expected an identifier such as pendubot (letters, digits, _)"),
        (["--set", "a1=null", "--gain", "k=3000"], f"{SYSTEMS / 'pendubot.yaml'}: cannot export with free parameters a1: give values with --set"),
    ],
)
def test_cli_bad_usage_exits_2(args: list[str], line: str) -> None:
    r = invoke("controller", SYSTEMS / "pendubot.yaml", *args)
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [line]


def test_cli_bad_file_exits_2_with_position(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    text = (SYSTEMS / "inertia_wheel.yaml").read_text().replace('V: "m3*(cos(q1) - 1)"', 'V: "m3*(cos(q1) - 1"')
    bad.write_text(text)
    r = invoke("controller", bad)
    assert r.exit_code == 2
    line = next(i for i, t in enumerate(text.splitlines(), 1) if t.startswith("V: "))
    assert r.stderr.startswith(f"{bad}:{line}:")


def test_c_identifier() -> None:
    assert c_identifier("cart-pole 2") == "cart_pole_2"
    assert c_identifier("2dof") == "_2dof"


@pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
def test_every_whitelisted_function_prints_in_python_and_c(tmp_path: Path) -> None:
    # Every function the expression parser accepts, in V (so in grad V: their
    # derivatives) and in the invariant (the functions themselves), plus pi and E,
    # which C99's math.h does not define.  The design is no longer valid (verdict
    # fail), but the law is still the law: both exports must equal simulate's.
    funcs = (
        "sec(q1) + csc(q1 + 2) + cot(q1 + 1) + asin(q1/3) + acos(q1/3) + atan(q1) + atan2(q1, 2)"
        " + sinh(q1) + cosh(q1) + tanh(q1) + asinh(q1) + acosh(q1 + 3) + atanh(q1/3) + exp(q1)"
        " + log(q1 + 2) + sqrt(q1 + 2) + abs(q1 + 5) + pi*E*q1"
    )
    text = (SYSTEMS / "inertia_wheel.yaml").read_text()
    text = text.replace('V: "m3*(cos(q1) - 1)"', f'V: "m3*(cos(q1) - 1) + ({funcs})/100"')
    text = text.replace('expr: "q2 + gam1*q1"', f'expr: "q2 + gam1*q1 + ({funcs})/1000"')
    assert text.count(funcs) == 2
    path = tmp_path / "funcs.yaml"
    path.write_text(text)
    s = load_system(path)
    gains = {"k": 3.0}
    py = generate_controller(s, gains, lang=Lang.PYTHON)
    assert not py.exportable  # q_d is no longer an equilibrium: the caller must allow it
    mod = import_python(py, tmp_path, "funcs_law")
    lib = build_c(generate_controller(s, gains, lang=Lang.C, name="funcs"), tmp_path)
    field = compile_field(s, gains)
    D = ctypes.c_double
    for q, p in _points(field, 5):
        ue = mod.u(q, p)
        assert _rel(ue, field.evaluate(np.concatenate([q, p]))[1]) <= REL
        out = (D * 1)()
        lib.funcs_u((D * 2)(*q), (D * 2)(*p), out)
        assert _rel(np.array(out[:]), ue) <= REL


def test_latex_states_the_law_and_its_constants() -> None:
    path = SYSTEMS / "vtol.yaml"
    plain = _code(path, False, Lang.LATEX).source
    corr = _code(path, True, Lang.LATEX).source
    for text in (plain, corr):
        body = [line for line in text.splitlines() if not line.startswith("%")]
        assert body[0] == "\\begin{align}" and body[-1] == "\\end{align}"
        assert body[1].startswith("u &= \\left(G^\\top G\\right)^{-1} G^\\top")
        assert "V_{dh}(q) &= \\frac{10}{2}" in text  # k1 = k2 = 10 from the file
    assert "C\\,(q - q_d)" not in plain and "C\\,(q - q_d)" in corr
    assert "C = \\left[" in corr
    assert "% corrected: no" in plain.splitlines()
