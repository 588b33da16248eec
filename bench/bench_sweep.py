"""Benchmark: ``idapbc sweep`` throughput, preparation time and memory.

Run as ``python bench/bench_sweep.py`` (``--quick`` for a smaller run).  It prints

(a) the Pendubot one-gain sweep (k log-spaced in [1e2, 1e5] x X0 in [26, 126],
    10^6 points): points per second of the numeric stage (``sweep.evaluate`` on
    65536-point chunks, no output), of a whole sweep streaming CSV to /dev/null,
    and the ratio against evaluating the same figures per point by sympy
    substitution (exact rationals, as ``check`` does; and sympy Floats), timed on
    a small subsample and extrapolated per point;
(b) the symbolic preparation of every file in systems/ for a sweep of its first
    gain and one M_d parameter: parse + build, condition (8) matrices, lambdify
    (cse) compile, and the model-check template run at the first point;
(c) the peak memory of whole sweeps (CSV to /dev/null) of 10^4, 10^5 and 10^6
    points, each in a fresh subprocess (``ru_maxrss``), and tracemalloc's peak of
    the Python allocations during a 10^6-point sweep.
"""

from __future__ import annotations

import argparse
import importlib
import os
import resource
import statistics
import subprocess
import sys
import time
from fractions import Fraction
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import sympy as sp  # noqa: E402

from idapbc_cli.model.spec import load_spec  # noqa: E402
from idapbc_cli.sweeps import points as pts  # noqa: E402
from idapbc_cli.sweeps import writers as wr  # noqa: E402

sw = importlib.import_module("idapbc_cli.sweeps.run")  # the module (idapbc_cli.sweeps.run is ip.sweep)

PENDUBOT = ROOT / "systems" / "pendubot.yaml"


def pendubot_grids(side: int) -> tuple[pts.Grid, pts.Grid]:
    return pts.parse_grid(f"k=100:100000:{side}:log"), pts.parse_grid(f"X0=26:126:{side}")


def numeric_stage(side: int, repeats: int) -> tuple[float, float, int]:
    """(prepare seconds, median points/s of evaluate over all chunks, points)."""
    src = pts.GridPoints(pendubot_grids(side))
    t0 = time.perf_counter()
    first = {k: float(v[0]) for k, v in src.at(np.array([0])).items()}
    model = sw.prepare(load_spec(PENDUBOT), src.names, first_point=first)
    prep = time.perf_counter() - t0
    rates = []
    for _ in range(repeats):
        t = time.perf_counter()
        n = 0
        for idx, vals in src.chunks((0, 1), sw.DEFAULT_CHUNK):
            sw.evaluate(model, idx, vals)
            n += len(idx)
        rates.append(n / (time.perf_counter() - t))
    return prep, statistics.median(rates), src.total


def whole_sweep(side: int, fmt: wr.Format = wr.Format.CSV) -> float:
    """Points per second of run_sweep streaming to /dev/null (no spot checks)."""
    req = sw.SweepRequest(path=PENDUBOT, grids=pendubot_grids(side), fmt=fmt, spot=0)
    with open(os.devnull, "w") as null:
        t = time.perf_counter()
        out = sw.run_sweep(req, stdout=null)
        return out.evaluated / (time.perf_counter() - t)


def sympy_per_point(samples: int, *, exact: bool) -> float:
    """Seconds per point to get the same figures by substituting into the sympy matrices."""
    from idapbc_cli.analysis.classify import classify_2x2, exact_bound, finsler, min_eig
    from idapbc_cli.analysis.condition import condition_matrices
    from idapbc_cli.base.exact import positive_definite
    from idapbc_cli.model.system import build_system

    system = build_system(load_spec(PENDUBOT), {"X0": "null"})
    cm = condition_matrices(system)
    X0 = next(s for s in system.free if str(s) == "X0")
    alpha = cm.alpha["k"]
    md_inv = system.inertia_desired_inv_at_qd()
    rng = np.random.default_rng(1)
    pts = list(zip(rng.uniform(26, 126, samples), np.geomspace(100, 1e5, samples), strict=True))

    def num(x: float) -> sp.Expr:
        return sp.Rational(Fraction(float(x))) if exact else sp.Float(float(x), 17)

    t = time.perf_counter()
    for x0, k in pts:
        sub = {X0: num(x0)}
        beta = cm.beta.xreplace(sub)
        positive_definite(sp.Matrix(md_inv.xreplace(sub)))  # Md_pd
        classify_2x2(alpha, beta)  # case, rho, (15)
        exact_bound(alpha, beta)  # exact bound
        finsler([alpha], beta)  # feasibility
        C = num(k) * alpha + beta
        positive_definite(C)  # given gain
        min_eig(C)
        sp.sqrt(sum(e**2 for e in cm.skew.xreplace(sub)))  # |S|
    return (time.perf_counter() - t) / samples


def _swept(spec) -> tuple[str, str]:  # type: ignore[no-untyped-def]
    """The first gain and a numeric parameter of M_d (else the first numeric parameter)."""
    gain = spec.invariants[0].gain
    md = spec.Md if spec.Md is not None else spec.Md_inv
    words = " ".join(s.value or "" for row in md or () for s in row)
    for ch in "*/+-()":
        words = words.replace(ch, " ")
    params = [n for n, s, _ in spec.parameters if s.is_number]
    return gain, next((n for n in params if n in words.split()), params[0])


def child_preparation(path: str) -> None:
    """Run in a fresh subprocess (cold caches): time the steps of sweep.prepare, then prepare."""
    import json

    from idapbc_cli.analysis.condition import condition_matrices
    from idapbc_cli.analysis.model_checks import run_checks
    from idapbc_cli.model.system import build_system, with_annihilator

    t0 = time.perf_counter()
    spec = load_spec(path)
    gain, param = _swept(spec)
    system = with_annihilator(build_system(spec, {param: "null"}))
    t1 = time.perf_counter()
    value = next(s.value for n, s, _ in spec.parameters if n == param)
    run_checks(build_system(spec, {param: value or "1"}))
    t2 = time.perf_counter()
    cm = condition_matrices(system)
    t3 = time.perf_counter()
    flat = [*cm.beta, *cm.skew, *cm.J, *(e for g in cm.gains for e in cm.alpha[g])]
    sp.lambdify(list(system.free), flat, modules="numpy", cse=True)
    t4 = time.perf_counter()
    print(json.dumps({"swept": f"{gain}, {param}", "parse": t1 - t0, "checks": t2 - t1, "cond": t3 - t2, "compile": t4 - t3}))


def child_prepare_total(path: str) -> None:
    """Run in a fresh subprocess: the wall time of sweep.prepare as a sweep calls it."""
    t0 = time.perf_counter()
    spec = load_spec(path)
    gain, param = _swept(spec)
    value = next(s.value for n, s, _ in spec.parameters if n == param)
    sw.prepare(spec, [gain, param], first_point={gain: 1.0, param: float(Fraction(value or "1"))})
    print(time.perf_counter() - t0)


def _child(*args: str) -> str:
    res = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True, check=True)
    return res.stdout.strip()


def preparation() -> list[tuple[str, dict[str, float], float]]:
    """Per system, each in fresh subprocesses: the steps, and prepare() as a whole."""
    import json

    out = []
    for path in sorted((ROOT / "systems").glob("*.yaml")):
        steps = json.loads(_child("--child-prep", str(path)))
        total = float(_child("--child-prepare", str(path)))
        out.append((path.name, steps, total))
    return out


def child_memory(side: int) -> None:
    """Run in a subprocess: one whole sweep, print ru_maxrss in MiB."""
    whole_sweep(side)
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def traced_peak(side: int) -> float:
    import tracemalloc

    req = sw.SweepRequest(path=PENDUBOT, grids=pendubot_grids(side), spot=0)
    with open(os.devnull, "w") as null:
        tracemalloc.start()
        sw.run_sweep(req, stdout=null)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return peak / 2**20


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10^5 points instead of 10^6")
    ap.add_argument("--child-memory", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-prep", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--child-prepare", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child_memory is not None:
        child_memory(args.child_memory)
        return 0
    if args.child_prep is not None:
        child_preparation(args.child_prep)
        return 0
    if args.child_prepare is not None:
        child_prepare_total(args.child_prepare)
        return 0
    side = 316 if args.quick else 1000

    print("(a) Pendubot, one gain, 2x2: sweep of k (log) x X0")
    prep, rate, total = numeric_stage(side, repeats=3)
    csv_rate = whole_sweep(side)
    per_exact = sympy_per_point(20, exact=True)
    per_float = sympy_per_point(20, exact=False)
    print(f"  points                          {total:>12,d}")
    print(f"  preparation (incl. checks)      {prep:>12.3f} s")
    print(f"  numeric stage                   {rate:>12.3g} points/s   (target >= 1e6)")
    print(f"  whole sweep, csv to /dev/null   {csv_rate:>12.3g} points/s")
    print(f"  sympy substitution, rationals   {1 / per_exact:>12.3g} points/s   ({per_exact * total / 3600:.1f} h for {total:,d}; ratio {rate * per_exact:,.0f}x)")
    print(f"  sympy substitution, Floats      {1 / per_float:>12.3g} points/s   ({per_float * total / 3600:.1f} h for {total:,d}; ratio {rate * per_float:,.0f}x)")

    print("\n(b) symbolic preparation per system, cold (fresh process, after imports), seconds")
    print("    parse+build, condition (8) matrices and lambdify compile: target < 1 s;")
    print("    checks: the model-check template at the first point (run_checks with numbers);")
    print("    prepare(): the whole preparation as a sweep runs it (all of the above)")
    print(f"  {'file':<20} {'swept':<12} {'parse+build':>11} {'cond. (8)':>10} {'compile':>8} {'sum':>6} {'checks':>7} {'prepare()':>10}")
    for name, st, total in preparation():
        core = st["parse"] + st["cond"] + st["compile"]
        print(
            f"  {name:<20} {st['swept']:<12} {st['parse']:>11.3f} {st['cond']:>10.3f} {st['compile']:>8.3f}"
            f" {core:>6.3f} {st['checks']:>7.3f} {total:>10.3f}"
        )

    print("\n(c) memory of whole sweeps (csv to /dev/null, chunks of 65536 points)")
    sides = (100, 316, 1000) if not args.quick else (100, 316)
    for s in sides:
        rss = float(_child("--child-memory", str(s)))
        print(f"  {s * s:>9,d} points: peak RSS {rss:8.1f} MiB")
    print(f"  tracemalloc peak of Python allocations, {side * side:,d} points: {traced_peak(side):.1f} MiB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
