"""Benchmark: re-solving the gain LMI through cvxpy Parameters vs rebuilding it.

Run as ``python bench/bench_lmi.py``.  For a 3x3 LMI with two rank-one ``alpha_i``
and random feasible data (fixed seed) it times, over several repeats,

* ``reuse``:   one :class:`idapbc_cli.analysis.lmi.LmiProblem`, re-solved with new numbers
  (parameter update only; cvxpy skips canonicalisation after the first solve);
* ``rebuild``: a new ``LmiProblem`` (new cvxpy Problem) for every solve;
* ``const``:   a plain cvxpy Problem with the data as constants, built every time
  (what code without Parameters would do); same scaling-free SDP, CLARABEL;
* ``solve_lmi+inf``: the cached :func:`idapbc_cli.analysis.lmi.solve_lmi` including the
  per-gain infima (1 + 2 SDPs per call),

and prints the median solves per second and the reuse/rebuild ratio.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from idapbc_cli.analysis.lmi import LmiOutcome, LmiProblem, solve_lmi  # noqa: E402

Data = tuple[list[np.ndarray], np.ndarray]


def random_feasible(rng: np.random.Generator) -> Data:
    """Two rank-one alphas and a beta positive on their common null space (Finsler)."""
    v1, v2 = rng.normal(size=(2, 3))
    beta = rng.normal(size=(3, 3))
    beta = (beta + beta.T) / 2
    w = np.cross(v1, v2)
    w /= np.linalg.norm(w)
    beta += (1.0 - w @ beta @ w) * np.outer(w, w)  # now w^T beta w = 1 > 0
    return [np.outer(v1, v1), np.outer(v2, v2)], beta


def const_solve(alphas: list[np.ndarray], beta: np.ndarray) -> float | None:
    """Min-gain SDP with constant data, built from scratch."""
    import cvxpy as cp

    k = cp.Variable(len(alphas))
    c = beta + sum(k[i] * alphas[i] for i in range(len(alphas)))
    eps = 1e-6 * max(1.0, float(np.linalg.norm(beta, 2)))
    prob = cp.Problem(cp.Minimize(cp.sum(k)), [c - eps * np.eye(3) >> 0, k >= 0])
    prob.solve(solver=cp.CLARABEL, warm_start=False)
    return None if k.value is None else float(np.sum(k.value))


def time_rate(fn: Callable[[Data], object], data: list[Data], repeats: int) -> list[float]:
    """Solves per second of ``fn`` over ``data``, one figure per repeat."""
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for d in data:
            fn(d)
        rates.append(len(data) / (time.perf_counter() - t0))
    return rates


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solves", type=int, default=40, help="solves per repeat")
    ap.add_argument("--repeats", type=int, default=7, help="number of repeats")
    ap.add_argument("--seed", type=int, default=20240611)
    args = ap.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    data = [random_feasible(rng) for _ in range(args.solves)]

    shared = LmiProblem(3, 2)
    shared.solve(*data[0])  # first solve compiles the parametrised problem
    outcomes = [shared.solve(*d).outcome for d in data]
    n_feasible = sum(o is LmiOutcome.FEASIBLE for o in outcomes)
    const_solve(*data[0])  # warm up imports
    solve_lmi(*data[0])

    cases: dict[str, Callable[[Data], object]] = {
        "reuse": lambda d: shared.solve(*d),
        "rebuild": lambda d: LmiProblem(3, 2).solve(*d),
        "const": lambda d: const_solve(*d),
        "solve_lmi+inf": lambda d: solve_lmi(*d, with_infimum=True),
    }
    medians: dict[str, float] = {}
    print(
        f"3x3 LMI, 2 gains, {args.solves} random feasible designs (seed {args.seed}), "
        f"{args.repeats} repeats; {n_feasible}/{len(data)} verified FEASIBLE"
    )
    for name, fn in cases.items():
        rates = time_rate(fn, data, args.repeats)
        medians[name] = statistics.median(rates)
        print(
            f"  {name:14s} median {medians[name]:8.1f} solves/s   "
            f"(min {min(rates):7.1f}, max {max(rates):7.1f}; "
            f"{1e3 / medians[name]:6.2f} ms/solve)"
        )
    print(f"  ratio reuse/rebuild = {medians['reuse'] / medians['rebuild']:.2f}x")
    print(f"  ratio reuse/const   = {medians['reuse'] / medians['const']:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
