"""Speed of a robust check (issue 20's target: <= 2 s).

A 2-DOF design (the corrected Acrobot at its probe gain) over a 3-parameter box
(c1, c2, c5 each -10%:+10%) with 10^4 interior samples besides the 8 vertices:
compiling the plant and the law once, then linearizing the perturbed loop at every
point on numpy stacks (Newton for the equilibrium included), eigenvalues and the
verdict.  Also the margins of the same design (grid and bisection, all sides in
one stack), and `tune`'s shape: a population of 64 designs x 1024 samples.

Figures are medians over repeats, in an already-warm process (the check itself,
without Python start-up and the nominal check).

Run: python bench/bench_robust.py [--repeats N] [--samples N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--samples", type=int, default=10_000)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    import numpy as np

    from idapbc_cli.analysis import robust as rb
    from idapbc_cli.analysis.check import CheckOptions, check_system, load_system

    system = load_system(ROOT / "systems" / "acrobot.yaml")
    res = check_system(system, CheckOptions(correct=True, margins=False))
    judged = res.correction.result  # type: ignore[union-attr]
    lin = judged.linearization
    C = np.array(judged.matrices.C.evalf(30).tolist(), dtype=float)
    box = rb.Box(tuple(rb.parse_perturb(f"{p}=-10%:+10%") for p in ("c1", "c2", "c5")), (), args.samples)

    whole, evals, marg, pop = [], [], [], []
    out = None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = rb.robustness(system, lin.gains, system.kv_floats(), C, box, with_margins=False)
        whole.append(time.perf_counter() - t0)
        model = rb.compile_loop(system, perturb=("c1", "c2", "c5"))
        design = rb.Design.one(model, lin.gains, system.kv_floats(), C)
        t0 = time.perf_counter()
        rb.evaluate_box(model, design, box)
        evals.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        rb.margins(model, design)
        marg.append(time.perf_counter() - t0)
        theta, lam, _ = rb.box_points(model, rb.Box(box.params, (), 1024))
        k = float(next(iter(lin.gains.values())))
        D = 64
        designs = rb.Design(
            np.linspace(0.8 * k, 1.6 * k, D)[:, None], np.repeat(design.Kv, D, axis=0), np.repeat(design.C, D, axis=0)
        )
        t0 = time.perf_counter()
        rb.worst_max_re(model, designs, theta, lam)
        pop.append(time.perf_counter() - t0)
    assert out is not None and out.box is not None
    b = out.box
    print(f"box: {b.points} points ({b.vertices} vertices), {b.hurwitz_points} hurwitz, worst max Re {b.worst_max_re:.4g}")
    print(f"{'robust check (compile + box)':<40} {statistics.median(whole):8.3f} s   (target <= 2 s)")
    print(f"{'  of which the box on a compiled model':<40} {statistics.median(evals):8.3f} s")
    print(f"{'margins of the design':<40} {statistics.median(marg):8.3f} s")
    print(f"{'worst max Re, 64 designs x 1032 points':<40} {statistics.median(pop):8.3f} s")


if __name__ == "__main__":
    main()
