"""`idapbc region`: a 41 x 41 map of a 2-DOF design, against solve_ivp start by start.

For the corrected Pendubot and Acrobot at their default gains (the corrected
design's probe), the default grid (q1, q2 over q_d +- 1, 41 x 41, zero momenta)
and the default horizon (10 time constants):

* map [s]: CPU time (``time.process_time``, one core) of the vectorized map
  (:func:`idapbc_cli.analysis.region.integrate_starts`), without the Lyapunov estimate;
* lyap [s]: CPU time of the Lyapunov estimate (10^5 points per round);
* ivp/start [s]: CPU time per start of ``scipy.integrate.solve_ivp`` (RK45 at the
  map's rtol/atol, the same law and classification events) on ``--ivp-starts``
  seeded starts of the grid, and the projected time for the 1681 starts;
* speed-up: projected solve_ivp time over the map's;
* the converged fraction (issue 21: 43% for the Pendubot, 10% for the Acrobot).

Targets: map <= 30 s, speed-up >= 10.

Run: python bench/bench_region.py [--ivp-starts N] [--systems pendubot acrobot]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--ivp-starts", type=int, default=40)
    ap.add_argument("--systems", nargs="*", default=["pendubot", "acrobot"])
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from scipy.integrate import solve_ivp

    from idapbc_cli.analysis.check import load_system
    from idapbc_cli.analysis.region import (
        ATOL,
        BOUND,
        P_BOUND,
        RTOL,
        TOL,
        default_axes,
        default_horizon,
        grid_states,
        integrate_starts,
        linearization,
        lyapunov_estimate,
    )
    from idapbc_cli.analysis.simulate import compile_field
    from idapbc_cli.design.controller import default_gains, file_correction

    print(f"{'system':<10} {'k':>10} {'T [s]':>7} {'conv %':>7} {'map [s]':>8} {'lyap [s]':>8} {'c':>9} {'ivp/start [s]':>13} {'ivp 1681 [s]':>12} {'speed-up':>8}")
    for name in args.systems:
        s = load_system(ROOT / "systems" / f"{name}.yaml")
        corr = file_correction(s, force=True)
        gains = default_gains(s, {}, correction=corr, purpose="map")
        field = compile_field(s, gains, correction=None if corr is None else corr.C_float())
        A = linearization(s, gains, None, corr)
        T, _ = default_horizon(A)
        names = [str(c) for c in s.q]
        qd = s.qd_floats()
        X0 = grid_states(names, qd, default_axes(names, qd), [0.0] * s.n)
        t0 = time.process_time()
        res = integrate_starts(field, X0, T)
        t_map = time.process_time() - t0
        conv = float(np.mean(res.outcome == 0))
        t0 = time.process_time()
        xd = np.concatenate([qd, np.zeros(s.n)])
        from scipy.linalg import solve_continuous_lyapunov

        P = solve_continuous_lyapunov(A.T, -np.eye(2 * s.n))
        D = X0 - xd
        c0 = max(1.0, float(np.max(np.einsum("Na,ab,Nb->N", D, P, D))))  # as region_map starts the search
        est = lyapunov_estimate(field, A, c0)
        t_lyap = time.process_time() - t0

        def conv_event(t: float, x: np.ndarray, xd: np.ndarray = xd) -> float:
            return float(np.linalg.norm(x - xd)) - TOL

        conv_event.terminal = True  # type: ignore[attr-defined]
        conv_event.direction = -1  # type: ignore[attr-defined]
        n = s.n

        def out_event(t: float, x: np.ndarray, xd: np.ndarray = xd, n: int = n) -> float:
            return min(BOUND - float(np.max(np.abs(x[:n] - xd[:n]))), P_BOUND - float(np.max(np.abs(x[n:]))))

        out_event.terminal = True  # type: ignore[attr-defined]
        rng = np.random.default_rng(7)
        pick = rng.choice(len(X0), size=min(args.ivp_starts, len(X0)), replace=False)
        t0 = time.process_time()
        with np.errstate(all="ignore"):
            for i in pick:
                solve_ivp(field.rhs, (0.0, T), X0[i], method="RK45", rtol=RTOL, atol=ATOL, events=[conv_event, out_event])
        per = (time.process_time() - t0) / len(pick)
        total = per * len(X0)
        print(
            f"{name:<10} {next(iter(gains.values())):>10.6g} {T:>7.4g} {100 * conv:>7.1f} {t_map:>8.2f} {t_lyap:>8.2f}"
            f" {est.c if est.c is not None else float('nan'):>9.4g} {per:>13.3f} {total:>12.1f} {total / t_map:>8.1f}"
        )


if __name__ == "__main__":
    main()
