"""Cost of the deadline's worker process (idapbc_cli/base/deadline.py), per job.

Three figures, medians over repeats, in one warm process:
* empty: ``run(lambda: None, 60)``, the fork, the pipe and the join alone;
* check inline / in worker: ``check_system`` of each bundled system without a
  deadline (in this process) and under ``run(..., 60)`` (forked, result pickled
  back); their difference is the overhead a user pays per file.

Run: python bench/bench_deadline.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _median(fn: object, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
    from idapbc_cli.base.deadline import run

    empty = _median(lambda: run(lambda: None, 60.0), max(args.repeats, 20))
    print(f"empty job in a worker: {empty * 1e3:.1f} ms")
    print(f"{'system':<16} {'inline [s]':>11} {'worker [s]':>11} {'overhead [ms]':>14}")
    over = []
    opts = CheckOptions()
    for f in sorted((ROOT / "systems").glob("*.yaml")):
        system = load_system(f)

        check_system(system, opts)  # warm the caches both routes share
        inline = _median(lambda s=system: check_system(s, opts), args.repeats)
        worker = _median(lambda s=system: run(lambda: check_system(s, opts), 60.0), args.repeats)
        over.append(worker - inline)
        print(f"{f.stem:<16} {inline:>11.3f} {worker:>11.3f} {(worker - inline) * 1e3:>14.1f}")
    print(f"median overhead per check: {statistics.median(over) * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
