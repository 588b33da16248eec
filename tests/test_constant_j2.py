"""A constant J2 enters the linearization (issue 23, "A constant J2 is dropped from the linearization").

The law's term ``(G^T G)^-1 G^T J2 M_d^-1 p`` is linear in p when J2 does not vanish at
(q_d, p = 0).  tests/data/constant_j2.yaml has a constant J2 that satisfies (4) and turns
the closed loop at check's probe from hurwitz (J2 dropped) into unstable.  The reference
here is independent of the package's A_cl: a central finite-difference Jacobian of the
plant (1), written out below from the file's M = I, V and G, closed with the law that
``idapbc controller`` exports, imported from the generated Python; and a plain sympy
linearization of the law written out below.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import sympy as sp
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
from idapbc_cli.cli import app
from idapbc_cli.design.controller import Lang, generate_controller

DATA = Path(__file__).resolve().parent / "data"
FILE = DATA / "constant_j2.yaml"
G = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])


def _grad_v(q: np.ndarray) -> np.ndarray:
    # V = 2 q1 q3 - 3 q2 q3 - q3^2 / 2 (the file's V, differentiated by hand)
    return np.array([2 * q[2], -3 * q[2], 2 * q[0] - 3 * q[1] - q[2]])


def _law(k: float, tmp: Path) -> ModuleType:
    code = generate_controller(load_system(FILE), {"k": k}, lang=Lang.PYTHON)
    path = tmp / "constant_j2_law.py"
    path.write_text(code.source)
    spec = importlib.util.spec_from_file_location("constant_j2_law", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fd_jacobian(law: ModuleType, h: float = 1e-6) -> np.ndarray:
    """d/dx of the plant q' = M^-1 p = p, p' = -grad V + G u(q, p) at x = 0 (M = I)."""

    def f(x: np.ndarray) -> np.ndarray:
        q, p = x[:3], x[3:]
        return np.concatenate([p, -_grad_v(q) + G @ np.asarray(law.u(q, p), dtype=float)])

    return np.column_stack([(f(h * e) - f(-h * e)) / (2 * h) for e in np.eye(6)])


def _sympy_jacobian(k: sp.Expr) -> sp.Matrix:
    """The law (3) with M = I and constant M_d closed on the plant, linearized by sympy."""
    q = sp.symbols("q1:4", real=True)
    p = sp.symbols("p1:4", real=True)
    Md = sp.Matrix([[3, -3, 0], [-3, 10, -4], [0, -4, 5]])
    J2 = sp.Matrix([[0, -5, 0], [5, 0, 0], [0, 0, 0]])
    Gs = sp.Matrix(G.astype(int).tolist())
    V = 2 * q[0] * q[2] - 3 * q[1] * q[2] - q[2] ** 2 / 2
    z = [5 * q[1] + 4 * q[2], q[0]]
    pv = sp.Matrix(p)
    H = pv.dot(pv) / 2 + V
    Hd = (pv.T * Md.inv() * pv)[0] / 2 + sum(k / 2 * zi**2 for zi in z)
    grad = lambda f: sp.Matrix([sp.diff(f, x) for x in q])  # noqa: E731
    u = (Gs.T * Gs).inv() * Gs.T * (grad(H) - Md * grad(Hd) + J2 * Md.inv() * pv) - Gs.T * Md.inv() * pv
    rhs = sp.Matrix.vstack(pv, -grad(H) + Gs * u)
    A = rhs.jacobian([*q, *p])
    return A.xreplace({x: 0 for x in (*q, *p)})


def test_check_linearization_includes_the_constant_j2(tmp_path: Path) -> None:
    system = load_system(FILE)
    res = check_system(system, CheckOptions())
    lin = res.linearization
    assert lin is not None
    k = lin.gains["k"]
    A_fd = _fd_jacobian(_law(k, tmp_path))
    fd_max = float(np.max(np.linalg.eigvals(A_fd).real))
    A_sp = np.array(_sympy_jacobian(sp.Rational(k)).evalf(30).tolist(), dtype=float)
    assert np.allclose(A_fd, A_sp, rtol=1e-6, atol=1e-6)
    assert fd_max > 0.1  # the true loop is unstable at the probe (+0.197)
    # Without the J2 term the same loop is hurwitz: that was check's wrong pass.
    A_noj2 = A_sp.copy()
    A_noj2[3:, 3:] = -G @ G.T @ np.linalg.inv(np.array([[3, -3, 0], [-3, 10, -4], [0, -4, 5]]))
    assert float(np.max(np.linalg.eigvals(A_noj2).real)) < -0.01
    assert lin.verdict.value == "unstable"
    assert abs(lin.max_real_part - fd_max) <= 1e-6 * max(1.0, abs(fd_max))
    assert res.verdict.value == "fail" and res.reason_code == "unstable"


def test_sweep_require_pass_fails_where_the_true_loop_is_unstable() -> None:
    # k = 0.05 and 0.125 are unstable with J2 (+0.45, +0.043 by the same finite differences).
    result = CliRunner().invoke(
        app, ["sweep", str(FILE), "--grid", "k=0.05:0.125:2", "--linearize", "--require", "pass"]
    )
    assert result.exit_code == 1, result.output
    rows = [r.split(",") for r in result.stdout.splitlines() if r[:1].isdigit()]
    assert [r[2] for r in rows] == ["fail", "fail"]


def test_sweep_max_re_matches_the_finite_difference_loop(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["sweep", str(FILE), "--grid", "k=0.125:0.125:1", "--linearize"])
    header, row = (line.split(",") for line in result.stdout.splitlines()[1:3])
    max_re = float(row[header.index("max_re")])
    A_fd = _fd_jacobian(_law(0.125, tmp_path))
    assert abs(max_re - float(np.max(np.linalg.eigvals(A_fd).real))) <= 1e-6
