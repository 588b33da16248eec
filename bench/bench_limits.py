"""How fast hostile input is refused (the speed targets that used to be test asserts).

Wall-clock figures depend on the machine and its load, so the test suite only checks
that these inputs are refused; this script times the refusals against their targets:
* each oversized number or exponent tower is refused by the parser in < 0.5 s;
* `1e999999999` is refused (scientific notation) in < 0.5 s, without building the number;
* a YAML alias bomb of 9**8 list visits is reported in < 2 s.

Run: python bench/bench_limits.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

HUGE = [
    "9**9**9**9",
    "2**100000",
    "q1**65",
    "q1**-65",
    "q1**64.5",
    "((2**64)**64)**64",
    "exp(exp(exp(100.0)))",
    "sqrt(" + "*".join(["123456789012345678901234567890"] * 40) + ")",
    "(" + "*".join(["123456789012345678901234567890"] * 90) + ")**2",
    "1e999999999",
]

BASE = """\
name: t
coordinates: [q1, q2]
parameters:
  g: 2
M: [[1, 0], [0, 1]]
V: "g*cos(q2)"
G: [[1], [0]]
Md: [[2, 1], [1, 3]]
invariants:
  - {expr: "q1 - q2", gain: k}
equilibrium: {q1: 0, q2: 0}
"""


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    import sympy

    from idapbc_cli.base.errors import IdapbcError
    from idapbc_cli.model.expr import parse_expression
    from idapbc_cli.model.spec import parse_spec

    names = {"q1": sympy.Symbol("q1"), "c": sympy.Integer(9)}

    def refuse(text: str) -> None:
        try:
            parse_expression(text, names)
        except IdapbcError:
            return
        raise SystemExit(f"not refused: {text[:40]}")

    print(f"{'input':<42} {'median [s]':>11} {'target [s]':>11}")
    worst = 0.0
    for text in [*HUGE, "c**c**c**c"]:
        t = median_time(lambda text=text: refuse(text), args.repeats)
        worst = max(worst, t)
        label = text if len(text) <= 40 else text[:37] + "..."
        print(f"{label:<42} {t:>11.4f} {0.5:>11.1f}")

    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 8)]
    bomb = BASE + "\n".join(lines) + "\n"

    def alias_bomb() -> None:
        try:
            parse_spec(bomb, "f.yaml")
        except IdapbcError:
            return
        raise SystemExit("alias bomb not refused")

    t = median_time(alias_bomb, args.repeats)
    print(f"{'YAML alias bomb (9**8 visits)':<42} {t:>11.4f} {2.0:>11.1f}")
    met = worst < 0.5 and t < 2.0
    print("targets met" if met else "TARGET MISSED")


if __name__ == "__main__":
    main()
