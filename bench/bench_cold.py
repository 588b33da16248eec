"""Cold start: wall time of one `idapbc check FILE` against the imports it cannot avoid.

Ratios (issue 22, item 6; target: at most 1.5 each):

* every one-gain file of systems/ (acrobot, ball_beam, cart_pole, inertia_wheel,
  pendubot) / ``python -c "import sympy, numpy"``;
* the LMI files of systems/ (vtol, cable_robot: two gains, the LMI route) /
  ``python -c "import cvxpy"``.

The machine is shared and noisy, so each command runs right after its reference, in
pairs: a round runs, for every command, its reference and then the command (and, with
``--before DIR``, the reference again and the command on the package in DIR), each a
fresh process.  A ratio is taken per pair, and the figure is the median over the
rounds (at least 7).  The medians of the wall times, and the ratio of the CPU times
(user + system of the child, less sensitive to the load than the wall time) are printed
with it, and the load average before and after.

Every command must exit as it does in a normal run (0 pass or 1 fail: never 2, 3 or 4),
and with ``--before`` the two packages must print the same bytes; the bench stops
otherwise, since a command that fails fast would look like a gain.

Byte code: both packages are byte-compiled first (``compileall``), as ``pip install``
does for a regular install and as the first run does for an editable one, since
``PYTHONDONTWRITEBYTECODE`` is set on the development machine.

Run: ``python bench/bench_cold.py [ROUNDS] [--before DIR] [--before-python PY] [--only NAME,...]``,
e.g. ``git archive HEAD~3 idapbc_cli | tar -x -C /tmp/before`` and then
``python bench/bench_cold.py 9 --before /tmp/before`` for a before/after in one run.
``--before-python`` runs the "before" package under another interpreter (a virtualenv
with other versions of the CLI stack, e.g. typer 0.29 against the pinned 0.28); the
references always run under the interpreter that runs the bench, so both variants are
measured against the same baselines.
``make bench`` runs it with the others.  The figures are in docs/benchmarks.md.

``--phases FILE`` prints instead where the time of one cold ``check FILE`` goes: in
each of ROUNDS fresh processes, the imports are made one group after the other
(sympy and numpy, or cvxpy and then sympy for an LMI file, then sympy's first ``Add``, which imports ``sympy.tensor`` and
``sympy.combinatorics``, typer, PyYAML, rich, the package's modules) and the command
then runs in that process (``--deadline 0``: no worker) with its steps timed; the
collector is off for the imports after the reference, as in the command
(parsing the arguments, ``load_system``, ``check_system``, rendering); the medians
over the rounds are printed, each as a share of the reference (``import sympy, numpy``
or ``import cvxpy``).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: ``-P``: the working directory (ROOT) is not put first on ``sys.path``; without it every
#: variant ran ROOT's package whatever its PYTHONPATH said, so ``--before DIR`` compared the
#: package with itself (found 2026-12-21; the typer 0.28/0.29 comparison, which changed the
#: interpreter and not the package, was unaffected).
CLI = ["-P", "-c", "import sys; from idapbc_cli.cli import main; sys.argv[0] = 'idapbc'; main()"]
ONE_GAIN = ("acrobot", "ball_beam", "cart_pole", "inertia_wheel", "pendubot")
LMI = ("vtol", "cable_robot")
REFERENCES = {"sympy": "import sympy, numpy", "cvxpy": "import cvxpy"}

#: The child of ``--phases``: groups of imports, then the command with its steps timed.
_PHASES = r"""
import json, sys, time
marks = [("start", time.perf_counter())]
def mark(name):
    marks.append((name, time.perf_counter()))
if "cvxpy" in sys.argv[2:]:
    import cvxpy
    mark("import cvxpy (the reference)")
    import sympy, numpy
    mark("import sympy (beyond cvxpy)")
else:
    import sympy, numpy
    mark("import sympy, numpy (the reference)")
import gc
gc.disable()  # as the command imports (cli.main; gc.freeze and on again after them)
x, y = sympy.symbols("x y")
x + y
mark("sympy's first Add (imports sympy.tensor, sympy.combinatorics)")
import typer
mark("import typer (its vendored click)")
import yaml
mark("import yaml (PyYAML)")
import rich.console, rich.table
mark("import rich (console, table)")
import idapbc_cli.analysis.check as chk, idapbc_cli.cli as cli, idapbc_cli.output.render as rnd
mark("the package's modules (cli, analysis.check, output.render)")
load, check, text = chk.load_system, chk.check_system, rnd.check_text
def load_system(*a, **k):
    mark("typer parses the arguments (and the command's own imports)")
    out = load(*a, **k)
    mark("load_system (parse and build the system)")
    return out
def check_system(*a, **k):
    out = check(*a, **k)
    mark("check_system (the analysis; imports on the way)")
    return out
def check_text(*a, **k):
    out = text(*a, **k)
    mark("render the text")
    return out
chk.load_system, chk.check_system, rnd.check_text = load_system, check_system, check_text
gc.enable()  # cli.main turns it off, and on again (frozen) after the command's imports
sys.argv = ["idapbc", "check", sys.argv[1], "--deadline", "0"]
try:
    cli.main()
except SystemExit:
    pass
mark("exit")
sys.stderr.write("PHASES " + json.dumps([(n, t - p) for (n, t), (_, p) in zip(marks[1:], marks)]) + "\n")
"""


@dataclass
class Series:
    """The timings of one command (or reference) over the rounds."""

    wall: list[float] = field(default_factory=list)
    cpu: list[float] = field(default_factory=list)
    ratio: list[float] = field(default_factory=list)  # wall / the reference run just before
    cpu_ratio: list[float] = field(default_factory=list)


def run(cmd: list[str], env: dict[str, str]) -> tuple[float, float, int, bytes]:
    """Wall and CPU seconds of one fresh process, its exit code and its stdout."""
    t0, w0 = os.times(), time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, env=env, check=False)
    wall, t1 = time.perf_counter() - w0, os.times()
    cpu = t1.children_user + t1.children_system - t0.children_user - t0.children_system
    return wall, cpu, done.returncode, done.stdout


def _version(python: str, dist: str) -> str:
    """The installed version of ``dist`` under ``python`` (``-`` when it is not installed)."""
    code = f"import importlib.metadata as m\ntry: print(m.version({dist!r}))\nexcept m.PackageNotFoundError: print('-')"
    return subprocess.run([python, "-c", code], capture_output=True, text=True, check=False).stdout.strip() or "?"


def phases(path: str, rounds: int) -> None:
    """Print where the time of one cold ``check PATH`` goes (see the module docstring)."""
    import json

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(ROOT / "idapbc_cli")], check=True)
    lmi = Path(path).stem in LMI
    load0 = os.getloadavg()
    runs: list[list[tuple[str, float]]] = []
    for _ in range(rounds + 1):  # the first warms the disk cache
        done = subprocess.run(
            [sys.executable, "-c", _PHASES, path, *(["cvxpy"] if lmi else [])],
            cwd=ROOT, capture_output=True, text=True, env=env, check=False,
        )
        line = [ln for ln in done.stderr.splitlines() if ln.startswith("PHASES ")]
        if not line:
            sys.exit(f"--phases {path}: the child printed no timings:\n{done.stderr[-2000:]}")
        runs.append(json.loads(line[-1][len("PHASES "):]))
    runs = runs[1:]
    load1 = os.getloadavg()
    names = [n for n, _ in runs[0]]
    med = {n: statistics.median(dict(r)[n] for r in runs) for n in names}
    ref = med[names[0]]
    total = statistics.median(sum(t for _, t in r) for r in runs)
    print(
        f"check {path}: {rounds} fresh processes, medians; load average before {load0[0]:.2f},"
        f" after {load1[0]:.2f} on {os.cpu_count()} cores; shares of {names[0]}"
    )
    for n in names:
        print(f"  {med[n]:7.3f} s  {med[n] / ref:5.2f}x  {n}")
    print(f"  {total:7.3f} s  {total / ref:5.2f}x  total (median of the sums; python's own start is not in it)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rounds", nargs="?", type=int, default=7)
    ap.add_argument("--before", type=Path, help="a checkout (the folder holding idapbc_cli/) to measure too")
    ap.add_argument("--before-python", type=Path, help="the interpreter of the --before variant (default: this one)")
    ap.add_argument("--only", help="comma-separated system names (default: all seven)")
    ap.add_argument("--phases", metavar="FILE", help="where the time of one cold check FILE goes, and nothing else")
    args = ap.parse_args()
    if args.phases:
        phases(args.phases, args.rounds)
        return
    names = [n for n in (*ONE_GAIN, *LMI) if not args.only or n in args.only.split(",")]
    variants = {"after": ROOT}
    pythons = {"after": sys.executable}
    if args.before is not None:
        variants["before"] = args.before.resolve()
        pythons["before"] = str(args.before_python or sys.executable)
    envs = {}
    for label, where in variants.items():
        subprocess.run([pythons[label], "-m", "compileall", "-q", str(where / "idapbc_cli")], check=True)
        envs[label] = {**os.environ, "PYTHONPATH": str(where)}
    ref_env = dict(os.environ)
    load0 = os.getloadavg()
    series: dict[tuple[str, str], Series] = {}
    refs: dict[str, Series] = {k: Series() for k in REFERENCES}
    for name in names:  # warm-up for the disk cache
        for label in variants:
            run([pythons[label], *CLI, "check", f"systems/{name}.yaml"], envs[label])
    for _ in range(args.rounds):
        for name in names:
            ref = "cvxpy" if name in LMI else "sympy"
            outputs = {}
            for label in variants:
                r_wall, r_cpu, _, _ = run([sys.executable, "-c", REFERENCES[ref]], ref_env)
                refs[ref].wall.append(r_wall)
                refs[ref].cpu.append(r_cpu)
                wall, cpu, code, out = run([pythons[label], *CLI, "check", f"systems/{name}.yaml"], envs[label])
                if code not in (0, 1):
                    sys.exit(f"check systems/{name}.yaml ({label}) exited {code}")
                outputs[label] = hashlib.sha256(out).hexdigest()
                s = series.setdefault((name, label), Series())
                s.wall.append(wall)
                s.cpu.append(cpu)
                s.ratio.append(wall / r_wall)
                s.cpu_ratio.append(cpu / r_cpu)
            if len(set(outputs.values())) > 1:
                sys.exit(f"check systems/{name}.yaml prints different bytes before and after")
    load1 = os.getloadavg()
    print(
        f"{args.rounds} rounds of pairs (reference, command), package byte-compiled; load average (1, 5, 15 min)"
        f" before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}"
        f" on {os.cpu_count()} cores"
    )
    for label, py in pythons.items():
        print(f"  {label}: {py}, typer {_version(py, 'typer')}")
    med = statistics.median
    for key, s in refs.items():
        if s.wall:
            print(f"  {REFERENCES[key]:28s} wall median {med(s.wall):6.3f} s (min {min(s.wall):.3f}), cpu {med(s.cpu):.3f} s")
    print(f"  {'command':28s} {'variant':7s} {'wall':>7s} {'ratio':>6s} {'cpu ratio':>9s}   (ratios: median over pairs; target <= 1.5)")
    for (name, label), s in series.items():
        ref = REFERENCES["cvxpy" if name in LMI else "sympy"]
        print(
            f"  check {name:22s} {label:7s} {med(s.wall):6.3f}s {med(s.ratio):6.2f} {med(s.cpu_ratio):9.2f}"
            f"   / {ref}"
        )


if __name__ == "__main__":
    main()
