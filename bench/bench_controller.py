"""`idapbc controller` per bundled system: generation time, code size, agreement.

Per file, at the file's gains or the probe of `check`:
* gen [s]: median wall time of `generate_controller` for Python and for C (it
  includes the `check` at these gains, timed alone in the "check" column);
* sizes: bytes of the Python module, the C file and the LaTeX, and the number
  of common subexpressions sympy's cse shares;
* agreement: the largest relative difference (max-norm) at 200 seeded points
  near (q_d, 0), with and without a seeded random correction C, between the
  exported Python and simulate's law, and between the C (through ctypes) and
  the Python;
* u() [us]: time of one call of the exported Python law.

Run: python bench/bench_controller.py [--repeats N]
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.util
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from idapbc_cli.analysis.check import load_system
    from idapbc_cli.analysis.simulate import compile_field
    from idapbc_cli.design.controller import Lang, default_gains, generate_controller, law_verdict

    cc = shutil.which("cc") or shutil.which("gcc")
    tmp = Path(tempfile.mkdtemp(prefix="idapbc-bench-"))
    print(
        f"{'system':<14} {'check [s]':>9} {'gen py [s]':>10} {'gen c [s]':>9} {'py [B]':>7} {'c [B]':>6}"
        f" {'tex [B]':>7} {'cse':>4} {'py vs sim':>10} {'c vs py':>10} {'u() [us]':>9}"
    )
    for f in sorted((ROOT / "systems").glob("*.yaml")):
        s = load_system(f)
        g = default_gains(s, {})
        t_check = statistics.median(_timed(lambda s=s, g=g: law_verdict(s, g)) for _ in range(args.repeats))
        t_py = statistics.median(_timed(lambda s=s, g=g: generate_controller(s, g, lang=Lang.PYTHON)) for _ in range(args.repeats))
        t_c = statistics.median(_timed(lambda s=s, g=g: generate_controller(s, g, lang=Lang.C)) for _ in range(args.repeats))
        tex = generate_controller(s, g, lang=Lang.LATEX)
        worst_py = worst_c = 0.0
        sizes: tuple[int, int, int] = (0, 0, len(tex.source.encode()))
        call_us = 0.0
        for corrected in (False, True):
            C = np.random.default_rng(11).normal(size=(s.m, s.n)) if corrected else None
            py = generate_controller(s, g, correction=C, lang=Lang.PYTHON)
            c = generate_controller(s, g, correction=C, lang=Lang.C)
            if not corrected:
                sizes = (len(py.source.encode()), len(c.source.encode()), sizes[2])
                ncse = py.shared_subexpressions
            stem = f"{f.stem}_{int(corrected)}"
            (tmp / f"{stem}.py").write_text(py.source)
            spec = importlib.util.spec_from_file_location(stem, tmp / f"{stem}.py")
            assert spec is not None and spec.loader is not None
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            field = compile_field(s, g, correction=C)
            fn = None
            if cc is not None:
                (tmp / f"{stem}.c").write_text(c.source)
                lib = tmp / f"lib{stem}.so"
                subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-shared", "-fPIC", "-o", str(lib), str(tmp / f"{stem}.c"), "-lm"], check=True)
                fn = getattr(ctypes.CDLL(str(lib)), f"{c.name}_u")
            rng = np.random.default_rng(1)
            D = ctypes.c_double
            for _ in range(200):
                q = field.qd + rng.uniform(-0.2, 0.2, s.n)
                p = rng.uniform(-0.2, 0.2, s.n)
                ue = mod.u(q, p)
                ur = field.evaluate(np.concatenate([q, p]))[1]
                worst_py = max(worst_py, float(np.max(np.abs(ue - ur)) / np.max(np.abs(ur))))
                if fn is not None:
                    out = (D * s.m)()
                    fn((D * s.n)(*q), (D * s.n)(*p), out)
                    worst_c = max(worst_c, float(np.max(np.abs(np.array(out[:]) - ue)) / np.max(np.abs(ue))))
            if not corrected:
                q, p = field.qd + 0.01, np.full(s.n, 0.01)
                reps = 2000
                t0 = time.perf_counter()
                for _ in range(reps):
                    mod.u(q, p)
                call_us = (time.perf_counter() - t0) / reps * 1e6
        c_txt = f"{worst_c:10.2e}" if cc is not None else f"{'no cc':>10}"
        print(
            f"{f.stem:<14} {t_check:9.3f} {t_py:10.3f} {t_c:9.3f} {sizes[0]:7d} {sizes[1]:6d} {sizes[2]:7d}"
            f" {ncse:4d} {worst_py:10.2e} {c_txt} {call_us:9.1f}"
        )


def _timed(fn: object) -> float:
    t0 = time.perf_counter()
    fn()  # type: ignore[operator]
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
