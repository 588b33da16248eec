"""Wall time of `idapbc check` per bundled system (issue 3's speed target).

Two figures per file, medians over repeats:
* cli: a fresh `idapbc check FILE --json` process, as a user or CI runs it
  (includes Python start-up and imports);
* core: `check_system` in an already-warm process (the work itself).

Run: python bench/bench_check.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from idapbc_cli.analysis.check import CheckOptions, check_system, load_system

    exe = Path(sys.executable).with_name("idapbc")
    files = sorted((ROOT / "systems").glob("*.yaml"))
    print(f"{'system':<16} {'cli median [s]':>15} {'core median [s]':>16}")
    for f in files:
        cli = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            subprocess.run([str(exe), "check", str(f), "--json"], capture_output=True, check=False)
            cli.append(time.perf_counter() - t0)
        core = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            check_system(load_system(f), CheckOptions())
            core.append(time.perf_counter() - t0)
        print(f"{f.stem:<16} {statistics.median(cli):>15.3f} {statistics.median(core):>16.3f}")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import idapbc_cli.cli"], check=True)
    print(f"import of the CLI module alone: {time.perf_counter() - t0:.3f} s")


if __name__ == "__main__":
    main()
