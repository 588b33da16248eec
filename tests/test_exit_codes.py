"""The command line's exit codes in one place (idapbc_cli/output/exit_codes.py).

docs/cli.md, "Exit codes": 0 pass, 1 fail, 2 invalid input, 3 inconclusive, 4 internal
error; several files give the most severe, invalid > fail > inconclusive > pass.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import idapbc_cli as ip
from idapbc_cli.analysis.check import out_of_time
from idapbc_cli.output.exit_codes import SEVERITY, table_exit_code, worst

ROOT = Path(__file__).resolve().parents[1]

#: The documented order, most severe first (docs/cli.md), written out rather than read from SEVERITY.
ORDER = [2, 1, 3, 0]


def test_worst_follows_the_documented_order() -> None:
    for r in range(1, 5):
        for codes in itertools.permutations(ORDER, r):
            assert worst(list(codes)) == min(codes, key=ORDER.index)
    assert worst([]) == 0
    assert worst([2, 130]) == 130  # a code outside the table (an interrupt) outranks them all
    assert set(SEVERITY) == set(ORDER)


def test_table_is_inconclusive_only_when_a_deadline_ran_out() -> None:
    """``table`` prints every verdict and exits 0, or 3 when a file's deadline ran out."""
    failing = ip.check(ROOT / "systems" / "pendubot.yaml")  # unstable at the probe: fail (systems/README.md)
    late = out_of_time("x.yaml", "x", 2, 1, ("k",), "the deadline of 1 s ran out during loading")
    assert failing.verdict.value == "fail" and late.reason_code == "out-of-time"
    assert table_exit_code([failing]) == 0
    assert table_exit_code([failing, late]) == 3
