"""`idapbc tune` per bundled system: time, evaluations and the decay rate reached.

Per file (gains of the file or the probe, `--correct`, Kv scalar):
* cli wall / cpu [s]: `idapbc tune FILE --correct` as a fresh process, from start to
  exit, verification by check included (median of --repeats runs); cpu is the
  process's user + system time, the "one core" figure of issue 19 (target: <= 5 s
  for a one-gain 2-DOF design);
* in-process [s]: `tune_system` alone in a warm process (search and verification);
* evaluations: candidates evaluated (global + local), the same in every run;
* sigma start -> tuned, and the time constant 1/sigma of the tuned design.

Also the VTOL with its `gains:` line removed and `--kv-max 100` (issue 19).

Run: python bench/bench_tune.py [--repeats N]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cli(path: Path, *extra: str) -> tuple[float, float]:
    """Wall and CPU time of one fresh `idapbc tune` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "idapbc_cli", "tune", str(path), "--correct", "--deadline", "0", *extra],
        check=True, capture_output=True, cwd=ROOT,
    )
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from idapbc_cli.analysis.check import load_system
    from idapbc_cli.design.tune import TuneOptions, tune_system

    tmp = Path(tempfile.mkdtemp(prefix="idapbc-bench-tune-"))
    vtol = tmp / "vtol_no_gains.yaml"
    vtol.write_text("".join(
        ln for ln in (ROOT / "systems" / "vtol.yaml").read_text().splitlines(True) if not ln.startswith("gains:")
    ))
    files = [*sorted((ROOT / "systems").glob("*.yaml")), vtol]
    print(
        f"{'system':<16} {'cli wall [s]':>12} {'cli cpu [s]':>11} {'in-proc [s]':>11} {'evals':>6}"
        f" {'sigma start':>11} {'sigma tuned':>11} {'1/sigma [s]':>11} {'zeta_min':>8}"
    )
    for f in files:
        extra = ("--kv-max", "100") if f == vtol else ()
        runs = [_cli(f, *extra) for _ in range(args.repeats)]
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        t = time.perf_counter()
        res = tune_system(load_system(f), TuneOptions(correct=True, kv_max=100.0))
        warm = time.perf_counter() - t
        name = "vtol (no gains)" if f == vtol else f.stem
        s0 = res.start.sigma if res.start is not None else float("nan")
        s1 = res.tuned.sigma if res.tuned is not None else float("nan")
        tau = res.tuned.time_constant if res.tuned is not None else float("nan")
        z = res.tuned.zeta_min if res.tuned is not None else float("nan")
        print(
            f"{name:<16} {wall:>12.2f} {cpu:>11.2f} {warm:>11.2f} {res.evaluations:>6}"
            f" {s0:>11.4g} {s1:>11.4g} {tau:>11.4g} {z:>8.4g}", flush=True,
        )


if __name__ == "__main__":
    main()
