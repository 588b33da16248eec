"""``idapbc simulate``: the plant (1) under the control law (3), integrated in time.

This module owns the nonlinear closed loop.  The model terms of the law
(:func:`idapbc_cli.analysis.law.law_terms`, shared with ``controller``) are compiled once
(``sympy.lambdify`` with common-subexpression elimination) into numpy
functions of q (and p for J2); the vector field is assembled numerically, so
no symbolic inverse of M is ever formed:

* ``q' = M^-1 p``
* ``p' = -grad_q H + G u``
* ``u = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p) - Kv G^T M_d^-1 p``

with ``H = 1/2 p^T M^-1 p + V`` and ``H_d = 1/2 p^T M_d^-1 p + V_dh``,
``V_dh = sum_i k_i/2 (z_i - z_i*)^2`` (7).  The unmatched gravity stays in the
loop, as in (10).  With a constant exactness correction C (m x n) the law is
``u_C = u - C (q - q_d)`` (``compile_field(..., correction=C)``).  Integration
is ``scipy.integrate.solve_ivp`` with LSODA (switches to a stiff method by
itself) in segments, so that an interrupted run keeps what it already wrote.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import sympy as sp

from ..base.deadline import step
from ..base.errors import UsageError
from ..model.system import System, with_annihilator
from .law import law_terms

FloatArray = np.ndarray

#: Integrator tolerances, stated in the output.
RTOL = 1e-8
ATOL = 1e-10
#: A state norm above this counts as blown up.
BLOWUP = 1e6
#: Right-hand-side evaluations allowed per output segment before the run counts as stalled
#: (the step size has collapsed: a singularity of M, M_d or the invariants, or finite-time escape).
MAX_EVALS_PER_SEGMENT = 10_000


class _Stalled(Exception):
    """Raised inside the right-hand side when a segment needs too many evaluations."""


@dataclass(frozen=True)
class ClosedLoopField:
    """The compiled closed-loop vector field of one system at fixed gains."""

    n: int
    m: int
    #: All q-dependent blocks of :func:`idapbc_cli.analysis.law.law_terms`, flat, in their order.
    f_q: Callable[..., Any]
    f_qp: Callable[..., Any] | None
    md_given_as_inverse: bool
    gains: tuple[float, ...]
    z_star: tuple[float, ...]
    Kv: FloatArray
    qd: FloatArray
    #: Constant m x n exactness correction C: the law becomes u - C (q - q_d); None for none.
    correction: FloatArray | None = None

    #: ``(name, shape)`` of each block in ``f_q``'s output.
    shapes: tuple[tuple[str, tuple[int, ...]], ...] = ()

    def _parts(self, q: FloatArray) -> dict[str, Any]:
        n = self.n
        flat = np.asarray(self.f_q(*q), dtype=float)
        B: dict[str, FloatArray] = {}
        k = 0
        for name, shape in self.shapes:
            size = int(np.prod(shape))
            B[name] = flat[k : k + size].reshape(shape)
            k += size
        return {
            "M": B["Mq"], "dM": list(B["dM"]), "Md_x": B["Mdx"], "dMd_x": list(B["dMdx"]),
            "gradV": B["gradV"], "G": B["G"], "z": B["z"], "gz": B["gz"].reshape(-1, n),
        }  # fmt: skip

    def evaluate(self, x: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        """Return ``(x', u, H_d)`` at state ``x = (q, p)``."""
        n = self.n
        q, p = x[:n], x[n:]
        P = self._parts(q)
        M = P["M"]
        Minv_p = np.linalg.solve(M, p)
        if self.md_given_as_inverse:
            Mdinv = P["Md_x"]
            Md = np.linalg.inv(Mdinv)
            dMdinv = P["dMd_x"]
        else:
            Md = P["Md_x"]
            Mdinv = np.linalg.inv(Md)
            dMdinv = [-Mdinv @ dMj @ Mdinv for dMj in P["dMd_x"]]
        k = np.asarray(self.gains)
        dz = P["z"] - np.asarray(self.z_star)
        gradVd = (k * dz) @ P["gz"] if len(k) else np.zeros(n)
        dH = np.array([-0.5 * Minv_p @ P["dM"][j] @ Minv_p for j in range(n)]) + P["gradV"]
        Mdinv_p = Mdinv @ p
        dHd = np.array([0.5 * p @ dMdinv[j] @ p for j in range(n)]) + gradVd
        G = P["G"]
        J2p = np.zeros(n)
        if self.f_qp is not None:
            J2 = np.asarray(self.f_qp(*q, *p), dtype=float).reshape(n, n)
            J2p = J2 @ Mdinv_p
        inner = dH - Md @ np.linalg.solve(M, dHd) + J2p
        u = np.linalg.solve(G.T @ G, G.T @ inner) - self.Kv @ (G.T @ Mdinv_p)
        if self.correction is not None:
            u = u - self.correction @ (q - self.qd)
        qdot = Minv_p
        pdot = -dH + G @ u
        Hd = 0.5 * p @ Mdinv_p + 0.5 * float(np.sum(k * dz * dz))
        return np.concatenate([qdot, pdot]), u, float(Hd)

    def rhs(self, t: float, x: FloatArray) -> FloatArray:
        """``solve_ivp`` right-hand side."""
        return self.evaluate(x)[0]


def _gain_values(system: System, gains: Mapping[str, float]) -> tuple[float, ...]:
    """One value per invariant (invariants that share a gain share its value)."""
    return tuple(float(gains[inv.gain]) for inv in system.invariants)


def compile_field(
    system: System,
    gains: Mapping[str, float],
    Kv: FloatArray | None = None,
    *,
    correction: FloatArray | None = None,
) -> ClosedLoopField:
    """Compile the closed loop of ``system`` at the given gains.

    Parameters
    ----------
    system
        A built system without free parameters.
    gains
        Gain name to value.
    Kv
        Damping gain (m x m); the file's or identity when None.
    correction
        A constant m x n matrix C (the exactness correction): the law becomes
        ``u_C(q, p) = u(q, p) - C (q - q_d)``.  None (the default) leaves (3) as it is.
    """
    s = with_annihilator(system)
    if s.free:
        raise UsageError(
            f"{s.spec.path}: cannot simulate with free parameters {', '.join(map(str, s.free))}: give values with --set"
        )
    missing = [g for g in s.gain_names if g not in gains]
    if missing:
        raise UsageError(f"no value for gain(s) {', '.join(missing)}: give --gain NAME=VALUE or gains: in the file")
    n, m = s.n, s.m
    q = list(s.q)
    terms = law_terms(s)
    q_blocks = terms.q_blocks
    f_q = sp.lambdify(q, [e for b in q_blocks for e in b.entries], modules="numpy", dummify=True, cse=True)
    f_qp = None
    j2 = terms.block("J2")
    if j2 is not None:
        f_qp = sp.lambdify([*q, *s.p], list(j2.entries), modules="numpy", dummify=True, cse=True)
    qd = np.array(s.qd_floats())
    z_star = terms.z_star_floats
    if Kv is None:
        Kv = s.kv_floats()
    C = None
    if correction is not None:
        C = np.array(correction, dtype=float).reshape(m, n)
    return ClosedLoopField(
        n, m, f_q, f_qp, terms.md_inverse, _gain_values(s, gains), z_star, Kv, qd, C,
        tuple((b.name, b.shape) for b in q_blocks),
    )  # fmt: skip


@dataclass(frozen=True)
class SimulationResult:
    """Summary of one simulation."""

    t_end: float
    t_requested: float
    completed: bool
    interrupted: bool
    blew_up_at: float | None
    stop_reason: str
    final_distance: float
    max_abs_u: float
    Hd_start: float
    Hd_end: float
    Hd_decreased: bool
    samples: int
    method: str
    rtol: float
    atol: float
    q0: tuple[float, ...]
    p0: tuple[float, ...]
    gains: dict[str, float]
    final_state: tuple[float, ...]

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "schema": "idapbc.simulate/1",
            "t_end": self.t_end,
            "t_requested": self.t_requested,
            "completed": self.completed,
            "interrupted": self.interrupted,
            "blew_up_at": self.blew_up_at,
            "stop_reason": self.stop_reason,
            "final_distance": self.final_distance,
            "max_abs_u": self.max_abs_u,
            "Hd_start": self.Hd_start,
            "Hd_end": self.Hd_end,
            "Hd_decreased": self.Hd_decreased,
            "samples": self.samples,
            "integrator": {"method": self.method, "rtol": self.rtol, "atol": self.atol},
            "q0": list(self.q0),
            "p0": list(self.p0),
            "gains": self.gains,
            "final_state": list(self.final_state),
        }


def simulate(
    field: ClosedLoopField,
    q0: Sequence[float],
    p0: Sequence[float],
    t_final: float,
    *,
    samples: int = 2001,
    csv_file: IO[str] | None = None,
    names: Sequence[str] = (),
    progress: Callable[[float], None] | None = None,
    gains: Mapping[str, float] | None = None,
) -> tuple[SimulationResult, FloatArray, FloatArray, FloatArray]:
    """Integrate the closed loop from ``(q0, p0)`` for ``t_final`` seconds.

    Rows ``t, q..., p..., u..., H_d`` are written to ``csv_file`` segment by
    segment, so an interruption (Ctrl-C) keeps what was written.  A state that
    is not finite or exceeds :data:`BLOWUP` stops the run with its time.

    Returns
    -------
    (SimulationResult, t, X, U)
        The summary, the sample times, states and inputs (rows).
    """
    step("simulation")
    from scipy.integrate import solve_ivp

    n = field.n
    x0 = np.concatenate([np.asarray(q0, float), np.asarray(p0, float)])
    grid = np.linspace(0.0, t_final, max(samples, 2))
    segments = max(1, min(100, len(grid) - 1))
    bounds = np.linspace(0, len(grid) - 1, segments + 1).astype(int)
    writer = csv.writer(csv_file) if csv_file is not None else None
    if writer is not None:
        header = ["t", *[f"q_{c}" for c in names], *[f"p_{c}" for c in names]]
        header += [f"u{i + 1}" for i in range(field.m)] + ["H_d"]
        writer.writerow(header)

    def blowup(t: float, x: FloatArray) -> float:
        return BLOWUP - float(np.max(np.abs(x))) if np.all(np.isfinite(x)) else -1.0

    blowup.terminal = True  # type: ignore[attr-defined]
    ts: list[float] = []
    xs: list[FloatArray] = []
    us: list[FloatArray] = []
    hds: list[float] = []
    x = x0
    blew: float | None = None
    interrupted = False

    def record(t: float, xv: FloatArray) -> None:
        xdot, u, hd = field.evaluate(xv)
        ts.append(t)
        xs.append(xv)
        us.append(u)
        hds.append(hd)
        if writer is not None:
            writer.writerow([repr(float(t)), *map(repr, map(float, xv)), *map(repr, map(float, u)), repr(hd)])

    stalled = False
    evals = [0]

    def rhs(t: float, xv: FloatArray) -> FloatArray:
        evals[0] += 1
        if evals[0] > MAX_EVALS_PER_SEGMENT:
            raise _Stalled(t)
        return field.rhs(t, xv)

    try:
        record(0.0, x0)
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            seg = grid[a : b + 1]
            evals[0] = 0
            with np.errstate(all="ignore"):
                try:
                    sol = solve_ivp(rhs, (seg[0], seg[-1]), x, method="LSODA", t_eval=seg[1:], rtol=RTOL, atol=ATOL, events=blowup)
                except _Stalled as st:
                    stalled = True
                    blew = float(st.args[0])
                    break
            # solve_ivp leaves y an empty list when it stops before the first t_eval point.
            ys = np.reshape(np.asarray(sol.y, dtype=float), (len(x), -1))
            for t, xv in zip(sol.t, ys.T, strict=True):
                if not np.all(np.isfinite(xv)):
                    break
                record(float(t), xv)
            if sol.status == 1 or sol.status == -1 or not np.all(np.isfinite(ys)):
                blew = float(sol.t_events[0][0]) if sol.status == 1 and len(sol.t_events[0]) else float(sol.t[-1] if len(sol.t) else seg[0])
                break
            x = ys[:, -1]
            if csv_file is not None:
                csv_file.flush()
            if progress is not None:
                progress(float(seg[-1]))
    except KeyboardInterrupt:
        interrupted = True
    except FloatingPointError:
        blew = ts[-1] if ts else 0.0
    T = np.asarray(ts)
    X = np.asarray(xs)
    U = np.asarray(us).reshape(len(ts), -1)
    final = X[-1]
    result = SimulationResult(
        t_end=float(T[-1]),
        t_requested=float(t_final),
        completed=blew is None and not interrupted and math.isclose(float(T[-1]), t_final, rel_tol=1e-9),
        interrupted=interrupted,
        blew_up_at=blew,
        stop_reason=(
            "interrupted" if interrupted else "stalled" if stalled else "blew up" if blew is not None else "completed"
        ),
        final_distance=float(np.linalg.norm(final[:n] - field.qd)),
        max_abs_u=float(np.max(np.abs(U))) if U.size else 0.0,
        Hd_start=hds[0],
        Hd_end=hds[-1],
        Hd_decreased=hds[-1] < hds[0],
        samples=len(ts),
        method="LSODA",
        rtol=RTOL,
        atol=ATOL,
        q0=tuple(float(v) for v in np.asarray(q0, float)),
        p0=tuple(float(v) for v in np.asarray(p0, float)),
        gains=dict(gains or {}),
        final_state=tuple(float(v) for v in final),
    )
    return result, T, X, U


def plot(path: Path, names: Sequence[str], T: FloatArray, X: FloatArray, U: FloatArray | None, title: str) -> None:
    """Save a PNG of q(t) (and u(t)) with matplotlib (the ``plot`` extra)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("--plot needs matplotlib: pip install 'idapbc[plot]'") from None
    rows = 2 if U is not None and U.size else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7, 2.6 * rows), sharex=True, squeeze=False)
    ax = axes[0][0]
    for i, c in enumerate(names):
        ax.plot(T, X[:, i], label=c)
    ax.set_ylabel("q")
    ax.legend(loc="best", fontsize="small")
    ax.set_title(title)
    if rows == 2 and U is not None:
        ax2 = axes[1][0]
        for j in range(U.shape[1]):
            ax2.plot(T, U[:, j], label=f"u{j + 1}")
        ax2.set_ylabel("u")
        ax2.legend(loc="best", fontsize="small")
    axes[-1][0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
