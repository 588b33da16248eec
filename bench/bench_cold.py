"""Cold start: wall time of one `idapbc check` against the imports it cannot avoid.

Ratios, each the median over REPEAT rounds of fresh processes:

* one-gain check (systems/pendubot.yaml) / ``python -c "import sympy, numpy"``
  (target: at most 1.5);
* LMI checks (systems/vtol.yaml, systems/cable_robot.yaml, two gains) /
  ``python -c "import cvxpy"`` (target: at most 1.5).

The machine is shared, so the baselines and the commands are interleaved:
every round runs each of them once, in turn, and a ratio is taken per round
(command / its baseline in the same round); the figure is the median of those
per-round ratios.  The load average before and after is printed with it.

Byte code: the package is byte-compiled first (``compileall``), as ``pip install``
does for a regular install and as the first run does for an editable one, unless
``PYTHONDONTWRITEBYTECODE`` is set (it is on the development machine, where every
run would otherwise compile the package's ~14,000 lines afresh: about 0.1 s of the
one-gain check).  ``--no-compile`` measures without it (stale ``__pycache__``
files are ignored by Python, so delete them for that).

Run: ``python bench/bench_cold.py [REPEAT] [--no-compile]`` (``make bench`` runs it with the
others; ``IDAPBC_COLD_PYTHONPATH`` points the commands at another checkout,
e.g. to measure a "before").  The figures are in docs/benchmarks.md.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ARGS = [a for a in sys.argv[1:] if not a.startswith("--")]
REPEAT = int(ARGS[0]) if ARGS else 15
COMPILE = "--no-compile" not in sys.argv
CLI = [sys.executable, "-c", "import sys; from idapbc_cli.cli import main; sys.argv[0] = 'idapbc'; main()"]
ENV = dict(os.environ)
if os.environ.get("IDAPBC_COLD_PYTHONPATH"):
    ENV["PYTHONPATH"] = os.environ["IDAPBC_COLD_PYTHONPATH"]

#: name -> (command, baseline name or None for a baseline)
RUNS: dict[str, tuple[list[str], str | None]] = {
    "import sympy, numpy": ([sys.executable, "-c", "import sympy, numpy"], None),
    "check pendubot (1 gain)": ([*CLI, "check", "systems/pendubot.yaml"], "import sympy, numpy"),
    "import cvxpy": ([sys.executable, "-c", "import cvxpy"], None),
    "check vtol (LMI)": ([*CLI, "check", "systems/vtol.yaml"], "import cvxpy"),
    "check cable_robot (LMI)": ([*CLI, "check", "systems/cable_robot.yaml"], "import cvxpy"),
}


def once(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, capture_output=True, env=ENV)
    return time.perf_counter() - t0


def main() -> None:
    pkg = Path(ENV.get("IDAPBC_COLD_PYTHONPATH") or ROOT) / "idapbc_cli"
    if COMPILE:
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(pkg)], check=True)
    load0 = os.getloadavg()
    for cmd, _ in RUNS.values():  # warm-up for the disk cache
        once(cmd)
    times: dict[str, list[float]] = {name: [] for name in RUNS}
    for _ in range(REPEAT):
        for name, (cmd, _) in RUNS.items():
            times[name].append(once(cmd))
    load1 = os.getloadavg()
    print(f"{REPEAT} interleaved rounds, package {'byte-compiled' if COMPILE else 'not byte-compiled'}; load average (1, 5, 15 min) "
          f"before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}"
          f" on {os.cpu_count()} cores")
    for name, (_, base) in RUNS.items():
        med = statistics.median(times[name])
        line = f"{name:26s} median {med:6.3f} s  (min {min(times[name]):6.3f} s)"
        if base is not None:
            ratios = [t / b for t, b in zip(times[name], times[base], strict=True)]
            line += (f"   ratio {statistics.median(ratios):.2f} median per round,"
                     f" {min(times[name]) / min(times[base]):.2f} of minima (target <= 1.5)")
        print(line)


if __name__ == "__main__":
    main()
