"""The Lyapunov identity of the corrected loop (docs/method.md, "The exactness correction").

With J_C symmetric, nu = M_d^-1 dp and

    W = 1/2 nu^T M_d nu + 1/2 dq^T (H + J_C) dq,   H = sum_i k_i alpha_i,

the linearized corrected loop gives dW/dt = -|Kv^(1/2) G^T M_d^-1 dp|^2. Checked here with a
non-identity SPD Kv on the Pendubot (m = 1, Kv = 5/2) and the VTOL (m = 2, a full 2 x 2 Kv).

The linearization is not taken from idapbc_cli: it is the central-difference Jacobian at
(q_d, 0) of the exported corrected law (``idapbc controller --correct --lang python``) closed
on the plant that tests/oracle.py builds from the file's M, V, G. H, J_C, M_d and G come from
the oracle (its own minimum-norm C). As a contrast, the uncorrected law at the same gains
obeys the other formula of docs/method.md,
dW/dt = -nu^T G Kv G^T nu - nu^T M_d M^-1 S dq with beta in place of J_C, whose second term
is not zero.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from oracle import build, correction, plant_field
from test_corrected_export_converges import export

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"

# Non-identity SPD damping, appended to a copy of the file.
KV = {"pendubot": 'Kv: [["5/2"]]\n', "vtol": 'Kv: [[2, "1/2"], ["1/2", 1]]\n'}


def f(X) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.array(X.evalf(30).tolist(), dtype=float)


def jacobian(rhs, x0: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = []
    for j in range(x0.size):
        e = np.zeros(x0.size)
        e[j] = h
        cols.append((rhs(x0 + e) - rhs(x0 - e)) / (2 * h))
    return np.column_stack(cols)


_cache: dict[tuple[str, bool], tuple] = {}  # type: ignore[type-arg]


def _setup(name: str, tmp_path: Path, corrected: bool):  # type: ignore[no-untyped-def]
    """The exported law on a copy of the file with KV, and the FD Jacobian of its loop.

    The uncorrected law is exported at the corrected law's (default) gains.
    """
    if (name, corrected) not in _cache:
        gains = None if corrected else dict(_setup(name, tmp_path, True)[1].GAINS)
        _cache[name, corrected] = _export(name, tmp_path, corrected, gains)
    return _cache[name, corrected]


def _export(name: str, tmp_path: Path, corrected: bool, gains: dict[str, float] | None):  # type: ignore[no-untyped-def]
    path = tmp_path / f"{name}.yaml"
    path.write_text((SYSTEMS / f"{name}.yaml").read_text() + KV[name])
    extra = [a for g, v in (gains or {}).items() for a in ("--gain", f"{g}={v!r}")]
    out = tmp_path / f"law_{name}_{'corrected' if corrected else 'plain'}.py"
    mod = export(path, out, *extra) if corrected else export(path, out, *extra, "--allow-fail", correct=False)
    pf = plant_field(path)
    x_eq = np.concatenate([pf.qd, np.zeros(pf.n)])
    A = jacobian(lambda x: pf.rhs(x, mod.u(x[: pf.n], x[pf.n :])), x_eq)
    return path, mod, A


@pytest.mark.parametrize("name", sorted(KV))
def test_corrected_loop_dissipates_exactly_the_damping(name: str, tmp_path: Path) -> None:
    path, mod, A = _setup(name, tmp_path, corrected=True)
    o = build(path)
    c = correction(o)
    assert c.exists and c.J_C is not None and c.C is not None
    Kv = f(o.Kv)
    assert not np.allclose(Kv, np.eye(o.m)) and np.linalg.eigvalsh(Kv).min() > 0
    assert np.asarray(mod.KV) == pytest.approx(Kv, rel=1e-15)
    n = o.n
    H = sum(mod.GAINS[g] * f(o.alpha[g]) for g in o.gains)
    JC, Md, Mdi, G = f(c.J_C), f(o.Md), f(o.Md_inv), f(o.G)
    assert np.allclose(JC, JC.T, rtol=0, atol=1e-12 * np.abs(JC).max())
    # The finite-difference linearization is the A_cl of docs/method.md with stiffness + G C.
    A_doc = f(o.A_cl({g: sp.Rational(v) for g, v in mod.GAINS.items()}, c.C))
    assert np.linalg.norm(A - A_doc) <= 1e-7 * np.linalg.norm(A_doc)
    # W is positive definite at the exported gains (they satisfy (8) with beta_C).
    assert np.linalg.eigvalsh(H + JC).min() > 0
    w, V = np.linalg.eigh(Kv)
    Kv_half = V @ np.diag(np.sqrt(w)) @ V.T
    rng = np.random.default_rng(18)
    for _ in range(20):
        dx = rng.standard_normal(2 * n)
        dq, dp = dx[:n], dx[n:]
        nu = Mdi @ dp
        ddx = A @ dx
        dq_dot, dp_dot = ddx[:n], ddx[n:]
        # d/dt of 1/2 nu^T M_d nu = 1/2 dp^T M_d^-1 dp, and of 1/2 dq^T (H + J_C) dq: the two
        # terms are large and cancel but for the damping (to 1e-14 of their size in practice).
        t_kin, t_pot = dp @ Mdi @ dp_dot, dq @ (H + JC) @ dq_dot
        expect = -float(np.sum((Kv_half @ G.T @ nu) ** 2))
        assert t_kin + t_pot == pytest.approx(expect, abs=1e-9 * (abs(t_kin) + abs(t_pot)))
        assert nu @ Md @ nu == pytest.approx(dp @ Mdi @ dp, rel=1e-12)


@pytest.mark.parametrize("name", sorted(KV))
def test_uncorrected_loop_has_the_circulatory_term(name: str, tmp_path: Path) -> None:
    # Same gains, no C: W with beta gains -nu^T M_d M^-1 S dq, which is not zero.
    path, mod, A = _setup(name, tmp_path, corrected=False)
    assert mod.CORRECTED is False
    o = build(path)
    n = o.n
    H = sum(mod.GAINS[g] * f(o.alpha[g]) for g in o.gains)
    beta, S, Md, Mdi, G, M, Kv = (f(X) for X in (o.beta, o.skew, o.Md, o.Md_inv, o.G, o.M, o.Kv))
    assert np.abs(S).max() > 0
    rng = np.random.default_rng(81)
    worst = 0.0
    for _ in range(20):
        dx = rng.standard_normal(2 * n)
        dq, dp = dx[:n], dx[n:]
        nu = Mdi @ dp
        ddx = A @ dx
        t_kin, t_pot = dp @ Mdi @ ddx[n:], dq @ (H + beta) @ ddx[:n]
        damping = -nu @ G @ Kv @ G.T @ nu
        circulatory = -nu @ Md @ np.linalg.solve(M, S @ dq)
        assert t_kin + t_pot == pytest.approx(damping + circulatory, abs=1e-7 * (abs(t_kin) + abs(t_pot)))
        worst = max(worst, abs(circulatory) / (abs(t_kin) + abs(t_pot)))
    # The skew term is 1e4 times the tolerance of the corrected identity above, so that one can fail.
    assert worst > 1e-5
