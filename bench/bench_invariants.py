"""Time of `idapbc invariants` per bundled system, with its invariants removed.

Each systems/ file is stripped of its `invariants:` block (into a temporary
directory) and completed again with `-o`. Figures per file, medians over
repeats:
* cli: a fresh `idapbc invariants FILE -o NEW.yaml` process (start-up and
  imports included), wall time and the CPU time of the child process;
* core: `run_invariants` in an already-warm process (the work itself).

Run: python bench/bench_invariants.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def strip_invariants(text: str) -> str:
    """The file without its flow-style `invariants:` block (the bundled files' style)."""
    out, skipping = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("invariants:"):
            skipping = True
            continue
        if skipping and line.startswith("  - {expr"):
            continue
        skipping = False
        out.append(line)
    return "".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from idapbc_cli.design.invariants import run_invariants

    exe = Path(sys.executable).with_name("idapbc")
    with tempfile.TemporaryDirectory() as tmp:
        print(f"{'system':<16} {'method':<16} {'cli wall [s]':>12} {'cli cpu [s]':>12} {'core [s]':>9}")
        for f in sorted((ROOT / "systems").glob("*.yaml")):
            src = Path(tmp) / f.name
            src.write_text(strip_invariants(f.read_text()))
            out = Path(tmp) / f"new_{f.name}"
            wall, cpu = [], []
            for _ in range(args.repeats):
                before = os.times()
                t0 = time.perf_counter()
                subprocess.run([str(exe), "invariants", str(src), "-o", str(out)], capture_output=True, check=False)
                wall.append(time.perf_counter() - t0)
                after = os.times()
                cpu.append(after.children_user - before.children_user + after.children_system - before.children_system)
            core = []
            method = ""
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                res = run_invariants(src)
                core.append(time.perf_counter() - t0)
                method = res.method.value
            print(
                f"{f.stem:<16} {method:<16} {statistics.median(wall):>12.2f}"
                f" {statistics.median(cpu):>12.2f} {statistics.median(core):>9.2f}"
            )


if __name__ == "__main__":
    main()
