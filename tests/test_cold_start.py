"""A one-gain ``idapbc check`` imports only what it needs (issue 22, cold start).

The figures of the cold start are in bench/bench_cold.py and docs/benchmarks.md (no
timed test here).  What is asserted is the set of heavy modules a command loads: the
LMI stack (cvxpy, scipy) only on the LMI route, no plotting or round-trip YAML, and
no multiprocessing for the deadline's worker (a fork and a pipe are all it needs), and
no pydantic (typer 0.29 builds a pydantic TypeAdapter for every option it parses, about
a fifth of a cold one-gain check: pyproject.toml pins typer below 0.29).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("cvxpy", "scipy", "matplotlib", "ruamel", "multiprocessing", "pydantic")

_RUN = """
import sys
from idapbc_cli.cli import main
sys.argv = ["idapbc", "check", *sys.argv[1:]]
try:
    main()
except SystemExit as exc:
    code = exc.code
heavy = sorted({m.split(".")[0] for m in sys.modules} & set(HEAVY))
print("EXIT", code, "HEAVY", ",".join(heavy) or "-", file=sys.stderr)
"""


def _loaded(*args: str) -> tuple[str, str]:
    done = subprocess.run(
        [sys.executable, "-c", f"HEAVY = {HEAVY!r}\n{_RUN}", *args], cwd=ROOT, capture_output=True, text=True, check=False
    )
    last = done.stderr.strip().splitlines()[-1].split()
    assert last[0] == "EXIT" and last[2] == "HEAVY", done.stderr
    return last[1], last[3]


@pytest.mark.parametrize("deadline", ["60", "0"])  # in the worker, and in this process
def test_one_gain_check_loads_no_lmi_stack_and_no_multiprocessing(deadline: str) -> None:
    # Pendubot: case A1, k > 68445/28 by (15), unstable at the probe: exit 1 (systems/README.md).
    code, heavy = _loaded("systems/pendubot.yaml", "--deadline", deadline)
    assert code == "1"
    assert heavy == "-"


def test_lmi_check_loads_cvxpy_but_not_the_rest() -> None:
    # VTOL: two gains, the LMI route (systems/README.md: feasible (CLARABEL)), fail: exit 1.
    code, heavy = _loaded("systems/vtol.yaml", "--deadline", "0")
    assert code == "1"
    assert heavy == "cvxpy,scipy"


@pytest.mark.parametrize("args", [["--help"], ["check", "--objective", "nope", "systems/pendubot.yaml"]])
def test_main_turns_the_collector_back_on(args: list[str], monkeypatch: pytest.MonkeyPatch) -> None:
    # main() turns the cyclic collector off for the imports (cli._imports_done turns it back
    # on); a command that ends before doing any work must not leave it off in this process.
    import gc

    from idapbc_cli import cli

    monkeypatch.setattr(sys, "argv", ["idapbc", *args])
    assert gc.isenabled()
    with pytest.raises(SystemExit) as exc:
        cli.main()
    assert exc.value.code == (0 if args == ["--help"] else 2)
    assert gc.isenabled()


def test_lambdify_does_not_import_numpys_submodules() -> None:
    # Given modules="numpy", sympy's lambdify builds its namespace by "from numpy import *",
    # which under numpy 2 imports every submodule named in numpy.__all__ (f2py, testing,
    # random, polynomial, ma, fft, ...): 0.08 s of a cold check (docs/benchmarks.md).
    # model.expr.numeric_function hands lambdify numpy's module objects instead.
    code = (
        "import sys\n"
        "from idapbc_cli.cli import main\n"
        "sys.argv = ['idapbc', 'check', 'systems/pendubot.yaml', '--deadline', '0']\n"
        "try:\n    main()\nexcept SystemExit as exc:\n    print('EXIT', exc.code, file=sys.stderr)\n"
        "print('NUMPY', ','.join(sorted(m for m in sys.modules if m.startswith('numpy.'))), file=sys.stderr)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False)
    lines = done.stderr.strip().splitlines()
    assert lines[-2] == "EXIT 1", done.stderr  # Pendubot: unstable at the probe (systems/README.md)
    loaded = set(lines[-1].split(" ", 1)[1].split(","))
    assert "numpy.linalg" in loaded  # the law's code does use it
    assert not loaded & {"numpy.f2py", "numpy.testing", "numpy.random", "numpy.polynomial", "numpy.ma", "numpy.fft"}
