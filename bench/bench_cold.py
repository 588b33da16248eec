"""Cold start: wall time of one `idapbc check` against the imports it cannot avoid.

Two ratios, each the median of REPEAT fresh processes:

* one-gain check (systems/pendubot.yaml) / ``python -c "import sympy, numpy"``
  (target: at most 1.5);
* LMI check (systems/vtol.yaml, two gains) / ``python -c "import cvxpy"``
  (target: at most 1.5).

Run: ``python bench/bench_cold.py`` (``make bench`` runs it with the others).
The figures are in README.md, "Benchmarks".
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPEAT = 7
CLI = [sys.executable, "-c", "import sys; from idapbc_cli.cli import main; sys.argv[0] = 'idapbc'; main()"]


def wall(cmd: list[str]) -> float:
    """Median wall time of ``cmd`` over REPEAT runs (after one warm-up for the disk cache)."""
    subprocess.run(cmd, cwd=ROOT, capture_output=True)
    times = []
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    base_sym = wall([sys.executable, "-c", "import sympy, numpy"])
    one = wall([*CLI, "check", "systems/pendubot.yaml"])
    base_cvx = wall([sys.executable, "-c", "import cvxpy"])
    lmi = wall([*CLI, "check", "systems/vtol.yaml"])
    print(f"import sympy, numpy            {base_sym:7.3f} s")
    print(f"idapbc check pendubot (1 gain)  {one:7.3f} s   ratio {one / base_sym:.2f} (target <= 1.5)")
    print(f"import cvxpy                    {base_cvx:7.3f} s")
    print(f"idapbc check vtol (LMI)         {lmi:7.3f} s   ratio {lmi / base_cvx:.2f} (target <= 1.5)")


if __name__ == "__main__":
    main()
