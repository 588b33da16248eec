"""Rendering of ``idapbc region``: text, JSON (``idapbc.region/1``), CSV and the PNG map.

Pure functions of a :class:`~idapbc_cli.analysis.region.RegionResult` (the PNG and
CSV writers write what they are given, nothing else).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import IO, Any

import numpy as np

from ..analysis.region import (
    HORIZON_CAP,
    HORIZON_TIME_CONSTANTS,
    P_BOUND,
    U_BOUND,
    Outcome,
    RegionResult,
)
from ..base.errors import UsageError
from ..base.fmt import fmt_compact

__all__ = ["region_csv", "region_dict", "region_png", "region_text", "require_matplotlib"]


def _f(x: float | None, digits: int = 4) -> str:
    if x is None:
        return "-"
    if math.isinf(x):
        return "inf"
    return f"{x:.{digits}g}"


def _horizon_line(r: RegionResult) -> str:
    if r.horizon_source == "decay rate":
        if math.isinf(r.time_constant):
            why = f"the linearization does not decay: the cap of {HORIZON_CAP:g} s"
        else:
            why = f"{HORIZON_TIME_CONSTANTS:g} time constants 1/sigma = {_f(r.time_constant)} s, capped at {HORIZON_CAP:g} s"
        return f"horizon: {_f(r.horizon)} s ({why})"
    return f"horizon: {_f(r.horizon)} s (given; time constant 1/sigma = {_f(r.time_constant)} s)"


def _lyapunov_line(r: RegionResult) -> str:
    ly = r.lyapunov
    if not ly.available:
        return f"Lyapunov estimate: not available ({ly.reason})"
    inside = sum(1 for v in (r.lyapunov_values or ()) if ly.c is not None and v <= ly.c)
    conv_in = sum(
        1 for v, o in zip(r.lyapunov_values or (), r.outcomes, strict=True)
        if ly.c is not None and v <= ly.c and o is Outcome.CONVERGED
    )  # fmt: skip
    capped = " (no sampled point up to the search's first level had dV/dt >= 0: it may be larger)" if ly.capped else ""
    return (
        f"Lyapunov estimate: {{V <= c}} with V = (x - x_d)^T P (x - x_d), A_cl^T P + P A_cl = -I, c = {_f(ly.c, 6)}{capped};"
        f" dV/dt < 0 at {ly.samples} sampled points of it (seed {ly.seed}, {ly.rounds} round(s)): a sampled estimate,"
        f" not a proof. Starts in it: {inside} of {r.total}, {conv_in} of them converged."
    )


def region_text(r: RegionResult) -> str:
    """The text summary of a region map."""
    axes = " x ".join(f"{name} in [{_f(v[0])}, {_f(v[-1])}] ({len(v)})" for name, v in r.axes)
    gains = ", ".join(f"{k} = {fmt_compact(v)}" for k, v in r.gains.items())
    lines = [f"{r.system}  ({r.file})  n = {r.n}, m = {r.m}"]
    lines.append(f"  law at {gains}, Kv = {[list(row) for row in r.Kv]}" + (", corrected: u - C (q - q_d)" if r.correction else ""))
    others = [c for c in r.coordinates if c not in {a for a, _ in r.axes}]
    lines.append(f"  starts: {axes}" + (f"; {', '.join(others)} at q_d" if others else "") + f"; p0 = {list(r.p0)}")
    lines.append("  " + _horizon_line(r))
    sat = f"; |u_j| saturated at {_f(r.u_max)}" if r.u_max is not None else ""
    lines.append(
        f"  converged: |x - x_d| < {_f(r.tol)}; diverged: non-finite, |q - q_d|_inf > {_f(r.bound)}, |p|_inf > {P_BOUND:g}, |u|_inf > {U_BOUND:g},"
        f" a collapsed step size{', or outside ' + r.domain if r.domain else ''}{sat}"
    )
    if r.domain is not None:
        lines.append(f"  law's domain (check's box around q_d): {r.domain}")
    total = r.total
    c, d, ns = (r.count(o) for o in Outcome)
    lines.append(f"  converged {c} of {total} ({100 * r.converged_fraction:.1f}%), diverged {d}, not settled {ns}")
    times = [t for t in r.t_converge if t is not None]
    if times:
        lines.append(f"  time to converge: {_f(min(times))} to {_f(max(times))} s (median {_f(float(np.median(times)))} s)")
    peaks = [p for p, o in zip(r.peak_u, r.outcomes, strict=True) if o is Outcome.CONVERGED]
    if peaks:
        lines.append(f"  peak |u| of the converged starts: {_f(min(peaks))} to {_f(max(peaks))}")
    reasons: dict[str, int] = {}
    for dv in r.divergences:
        if dv is not None:
            reasons[dv.describe] = reasons.get(dv.describe, 0) + 1
    for why, k in reasons.items():
        lines.append(f"    diverged {k}: {why}")
    lines.append("  " + _lyapunov_line(r))
    lines.append(f"  integrator: Dormand-Prince 5(4) per start, rtol {r.rtol:g}, atol {r.atol:g}; {r.evaluations} state evaluations")
    return "\n".join(lines)


def region_dict(r: RegionResult) -> dict[str, Any]:
    """The JSON document ``idapbc.region/1``."""
    ly = r.lyapunov
    starts = []
    for i, q in enumerate(r.starts().tolist()):
        dv = r.divergences[i]
        starts.append({
            "q": q,
            "outcome": r.outcomes[i].value,
            "reason": None if dv is None else dv.value,
            "t_converge": r.t_converge[i],
            "peak_u": r.peak_u[i],
            "steps": r.steps[i],
            "V": None if r.lyapunov_values is None else r.lyapunov_values[i],
        })  # fmt: skip
    return {
        "schema": "idapbc.region/1",
        "file": r.file,
        "system": r.system,
        "n": r.n,
        "m": r.m,
        "coordinates": list(r.coordinates),
        "gains": dict(r.gains),
        "Kv": [list(row) for row in r.Kv],
        "correction": None if r.correction is None else [list(row) for row in r.correction],
        "qd": list(r.qd),
        "p0": list(r.p0),
        "axes": [{"name": name, "values": list(v)} for name, v in r.axes],
        "horizon": {
            "seconds": r.horizon,
            "source": r.horizon_source,
            "time_constant": None if math.isinf(r.time_constant) else r.time_constant,
        },
        "classification": {
            "tol": r.tol, "q_bound": r.bound, "p_bound": P_BOUND, "u_bound": U_BOUND, "u_max": r.u_max, "domain": r.domain,
            "domain_box": None if r.domain_box is None else [
                {"coordinate": c, "lo": None if math.isinf(lo) else lo, "hi": None if math.isinf(hi) else hi}
                for c, (lo, hi) in zip(r.coordinates, r.domain_box, strict=True)
            ],
        },  # fmt: skip
        "integrator": {"method": "Dormand-Prince 5(4), a step size per start", "rtol": r.rtol, "atol": r.atol, "evaluations": r.evaluations},
        "counts": {o.value: r.count(o) for o in Outcome},
        "converged_fraction": r.converged_fraction,
        "lyapunov": {
            "available": ly.available,
            "c": ly.c,
            "P": [list(row) for row in ly.P],
            "samples": ly.samples,
            "seed": ly.seed,
            "rounds": ly.rounds,
            "capped": ly.capped,
            "reason": ly.reason,
            "note": "a sampled estimate, not a proof",
        },
        "starts": starts,
    }


def region_csv(r: RegionResult, fh: IO[str]) -> None:
    """One row per start: the grid's coordinates, outcome, reason, time to converge, peak |u|, steps, V."""
    w = csv.writer(fh, lineterminator="\n")
    w.writerow([*(name for name, _ in r.axes), "outcome", "reason", "t_converge", "peak_u", "steps", "V"])
    for i, q in enumerate(r.starts().tolist()):
        dv = r.divergences[i]
        t = r.t_converge[i]
        V = None if r.lyapunov_values is None else r.lyapunov_values[i]
        w.writerow([
            *map(repr, q), r.outcomes[i].value, "" if dv is None else dv.value, "" if t is None else repr(t),
            repr(r.peak_u[i]), r.steps[i], "" if V is None else repr(V),
        ])  # fmt: skip


def require_matplotlib(option: str = "-o") -> None:
    """Refuse early (exit 2) when the PNG map cannot be drawn."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError(f"{option}: the PNG map needs matplotlib, the 'plot' extra: pip install 'idapbc[plot]'") from None


def region_png(r: RegionResult, path: Path) -> None:
    """The map: time to converge and peak |u| over the grid, q_d marked, the Lyapunov estimate's boundary drawn.

    Diverged starts are dark grey, not-settled ones light grey.  A one-axis grid is
    drawn as a strip.  The PNG carries no software stamp (same input, same bytes).
    """
    require_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    shape = r.shape
    two = len(shape) == 2
    ny = shape[1] if two else 1
    nx = shape[0]
    xv = np.asarray(r.axes[0][1])
    yv = np.asarray(r.axes[1][1]) if two else np.array([0.0])
    outc = np.array([list(Outcome).index(o) for o in r.outcomes]).reshape(nx, ny)
    tc = np.array([np.nan if t is None else t for t in r.t_converge]).reshape(nx, ny)
    pu = np.array(r.peak_u).reshape(nx, ny)
    pu = np.where(outc == 0, pu, np.nan)

    def extent(v: np.ndarray) -> tuple[float, float]:
        if len(v) == 1:
            return float(v[0]) - 0.5, float(v[0]) + 0.5
        dv = (float(v[-1]) - float(v[0])) / (len(v) - 1)
        return float(v[0]) - dv / 2, float(v[-1]) + dv / 2

    ext = (*extent(xv), *extent(yv))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    back = np.where(outc == 1, 0.0, np.where(outc == 2, 1.0, np.nan))
    grey = ListedColormap(["0.35", "0.85"])
    for ax, data, label in ((axes[0], tc, "time to converge [s]"), (axes[1], pu, "peak |u| (converged starts)")):
        ax.imshow(back.T, origin="lower", extent=ext, cmap=grey, vmin=0, vmax=1, aspect="auto", interpolation="nearest")
        if np.isfinite(data).any():
            im = ax.imshow(data.T, origin="lower", extent=ext, cmap="viridis", aspect="auto", interpolation="nearest")
            fig.colorbar(im, ax=ax, label=label)
        names = [name for name, _ in r.axes]
        qd = [r.qd[list(r.coordinates).index(nm)] for nm in names]
        ax.plot(qd[0], qd[1] if two else 0.0, marker="+", color="red", ms=14, mew=2, label="q_d", ls="none")
        ly = r.lyapunov
        if two and ly.available and ly.c is not None:
            gx, gy = np.meshgrid(np.linspace(ext[0], ext[1], 201), np.linspace(ext[2], ext[3], 201), indexing="ij")
            X = np.tile(np.concatenate([np.asarray(r.qd), np.asarray(r.p0)]), (gx.size, 1))
            X[:, r.coordinates.index(names[0])] = gx.ravel()
            X[:, r.coordinates.index(names[1])] = gy.ravel()
            V = ly.value(X, np.concatenate([np.asarray(r.qd), np.zeros(r.n)])).reshape(gx.shape)
            if V.min() < ly.c:
                ax.contour(gx, gy, V, levels=[ly.c], colors="red", linewidths=1.2)
                ax.plot([], [], color="red", lw=1.2, label="V = c (sampled Lyapunov estimate)")
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1] if two else "")
        ax.legend(loc="upper right", fontsize="small")
    fig.suptitle(
        f"{r.system}: converged {r.count(Outcome.CONVERGED)} of {r.total} ({100 * r.converged_fraction:.1f}%),"
        f" horizon {_f(r.horizon)} s; dark: diverged, light: not settled"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
