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

from ..base.deadline import step
from ..base.errors import UsageError
from ..model.expr import numeric_function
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


def _quad(D: FloatArray, v: FloatArray) -> FloatArray:
    """``v^T D[:, j] v`` for each j: D (N, n, n, n), v (N, n) -> (N, n)."""
    return np.asarray(np.einsum("Nja,Na->Nj", np.einsum("Njab,Nb->Nja", D, v), v))


def _inv(A: FloatArray) -> FloatArray:
    """``A[i]^-1`` for a stack A (N, k, k); NaN in the rows where A[i] is singular.

    1 x 1 and 2 x 2 in closed form (the batched LAPACK call costs more than the
    arithmetic at these sizes), larger ones with :func:`numpy.linalg.inv`.
    """
    k = A.shape[-1]
    with np.errstate(all="ignore"):
        if k == 1:
            return np.asarray(np.where(A != 0, 1.0 / A, np.nan))
        if k == 2:
            a, b, c, d = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
            det = a * d - b * c
            det = np.where(det != 0, det, np.nan)
            out = np.empty_like(A)
            out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = d / det, -b / det, -c / det, a / det
            return out
    try:
        return np.linalg.inv(A)
    except np.linalg.LinAlgError:
        out = np.full(A.shape, np.nan)
        for i in range(A.shape[0]):
            try:
                out[i] = np.linalg.inv(A[i])
            except np.linalg.LinAlgError:
                pass
        return out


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
    #: Saturation of the law: each input clipped to ``[-u_max, u_max]``; None for none.
    u_max: float | None = None

    def _parts(self, Q: FloatArray) -> dict[str, FloatArray]:
        """The blocks of the law at the rows of ``Q`` (N x n), each with a leading axis N."""
        N = Q.shape[0]
        out = self.f_q(*Q.T)
        flat = np.empty((N, len(out)))
        for i, e in enumerate(out):
            flat[:, i] = e  # a constant entry broadcasts
        B: dict[str, FloatArray] = {}
        k = 0
        for name, shape in self.shapes:
            size = int(np.prod(shape))
            B[name] = flat[:, k : k + size].reshape((N, *shape))
            k += size
        return B

    def evaluate_batch(self, X: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The closed loop at the rows of ``X`` (N x 2n): ``(X', U, H_d)``, shapes (N, 2n), (N, m), (N,).

        The one evaluation of the law (3) (with the correction and the saturation
        ``|u_j| <= u_max`` when the field has them): :meth:`evaluate` is its row of one.
        A row where M, M_d or G^T G is singular, or where a block is not finite, gets
        NaN in that row only.
        """
        n = self.n
        X = np.asarray(X, dtype=float)
        N = X.shape[0]
        Q, P = X[:, :n], X[:, n:]
        with np.errstate(all="ignore"):
            B = self._parts(Q)
            Minv = _inv(B["Mq"])
            Minv_p = np.einsum("Nab,Nb->Na", Minv, P)
            if self.md_given_as_inverse:
                Mdinv = B["Mdx"]
                Md = _inv(Mdinv)
                dMdinv = B["dMdx"]
            else:
                Md = B["Mdx"]
                Mdinv = _inv(Md)
                dMdinv = -np.einsum("Nab,Njbd->Njad", Mdinv, np.einsum("Njbc,Ncd->Njbd", B["dMdx"], Mdinv))
            k = np.asarray(self.gains, dtype=float)
            dz = B["z"] - np.asarray(self.z_star, dtype=float)
            gradVd = np.einsum("Ni,Nij->Nj", k * dz, B["gz"]) if len(k) else np.zeros((N, n))
            dH = -0.5 * _quad(B["dM"], Minv_p) + B["gradV"]
            Mdinv_p = np.einsum("Nab,Nb->Na", Mdinv, P)
            dHd = 0.5 * _quad(dMdinv, P) + gradVd
            G = B["G"]
            inner = dH - np.einsum("Nab,Nb->Na", Md, np.einsum("Nbc,Nc->Nb", Minv, dHd))
            if self.f_qp is not None:
                outp = self.f_qp(*Q.T, *P.T)
                J2 = np.empty((N, len(outp)))
                for i, e in enumerate(outp):
                    J2[:, i] = e
                inner = inner + np.einsum("Nab,Nb->Na", J2.reshape(N, n, n), Mdinv_p)
            GtG = np.einsum("Nai,Naj->Nij", G, G)
            Gt_Mdinv_p = np.einsum("Nai,Na->Ni", G, Mdinv_p)
            U = np.einsum("Nij,Nj->Ni", _inv(GtG), np.einsum("Nai,Na->Ni", G, inner))
            U = U - Gt_Mdinv_p @ np.asarray(self.Kv, dtype=float).T
            if self.correction is not None:
                U = U - (Q - self.qd) @ self.correction.T
            if self.u_max is not None:
                U = np.clip(U, -self.u_max, self.u_max)
            pdot = -dH + np.einsum("Nai,Ni->Na", G, U)
            Hd = 0.5 * np.sum(P * Mdinv_p, axis=1) + 0.5 * np.sum(k * dz * dz, axis=1)
        return np.concatenate([Minv_p, pdot], axis=1), U, Hd

    def evaluate(self, x: FloatArray) -> tuple[FloatArray, FloatArray, float]:
        """Return ``(x', u, H_d)`` at state ``x = (q, p)`` (:meth:`evaluate_batch` of one row)."""
        xdot, u, hd = self.evaluate_batch(np.asarray(x, dtype=float).reshape(1, -1))
        return xdot[0], u[0], float(hd[0])

    def rhs(self, t: float, x: FloatArray) -> FloatArray:
        """``solve_ivp`` right-hand side."""
        return self.evaluate(x)[0]


#: Where a run starts without ``--q0``: q_d plus this in every coordinate (at rest).
START_OFFSET = 0.02


def initial_state(
    names: Sequence[str], qd: Sequence[float], q0: Mapping[str, float], p0: Mapping[str, float]
) -> tuple[list[float], list[float]]:
    """The initial state ``(q0, p0)`` of a run, in the order of ``names``.

    The given coordinates take their values and the others start at q_d; with no
    coordinate given at all, every one starts at ``q_d + START_OFFSET``.  Momenta not
    given are 0.

    Parameters
    ----------
    names
        The coordinates.
    qd
        The equilibrium, one value per coordinate.
    q0, p0
        Given coordinates and momenta by coordinate name.
    """
    offset = 0.0 if q0 else START_OFFSET
    q = {c: float(v) + offset for c, v in zip(names, qd, strict=True)}
    q.update(q0)
    p = dict.fromkeys(names, 0.0)
    p.update(p0)
    return [q[c] for c in names], [p[c] for c in names]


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
    f_q = numeric_function(q, [e for b in q_blocks for e in b.entries], modules="numpy", cse=True)
    f_qp = None
    j2 = terms.block("J2")
    if j2 is not None:
        f_qp = numeric_function([*q, *s.p], list(j2.entries), modules="numpy", cse=True)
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

    def __repr__(self) -> str:
        """``SimulationResult(stop='completed', t_end=10, ...)``, at most 200 characters (the dataclass's was 470)."""
        from ..base.reprs import short_repr

        return short_repr("SimulationResult", [
            ("stop", self.stop_reason), ("t_end", self.t_end), ("final_distance", self.final_distance),
            ("max_abs_u", self.max_abs_u), ("Hd_decreased", self.Hd_decreased), ("samples", self.samples),
            ("gains", self.gains),
        ])  # fmt: skip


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
