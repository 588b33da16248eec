"""The numeric values of compiled expressions do not depend on the process's history.

sympy's ``lambdify(..., dummify=True)`` named the arguments after sympy's global
``Dummy`` counter, and the printer orders the terms of a sum by those names as
text (``_Dummy_100`` before ``_Dummy_99``), so the last bits of a 30-digit model
check depended on what the process had built before (``check A B`` against
``check B``).  The reference here is a fresh interpreter computing the same
figure: the in-process value, after sympy's counter has been pushed to just
below a power of ten (where the old names changed their text order), must be
bit-identical to it.  Declared names never reach the generated code: the helper
renames every symbol (``mpf``, ``sin``, ``Dummy``, ``x0`` as cse names them, ...).
The expression is an identity (hand: ``sin^2 + cos^2 = 1``
and a binomial expanded), so its 30-digit value is rounding noise below 1e-25.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import mpmath
import numpy as np
import pytest
import sympy as sp

from idapbc_cli.model.expr import numeric_function

ROOT = Path(__file__).resolve().parent.parent
PENDUBOT = ROOT / "systems" / "pendubot.yaml"

#: Builds the residual (an identity in q1, q2 with many terms) and prints the
#: sampled figures' reprs; run both in this process and in a fresh one.
SCRIPT = f"""
import sympy as sp
from idapbc_cli.analysis.check import load_system
from idapbc_cli.analysis.model_checks import sampled_residual

s = load_system({str(PENDUBOT)!r})

def figures():
    a, b = s.q
    u = sp.Rational(1, 3) * a + sp.Rational(2, 7) * b
    ident = [
        sp.sin(u) ** 2 + sp.cos(u) ** 2 - 1 + sp.exp(b) * (a - b) - sp.exp(b) * a + sp.exp(b) * b,
        sp.expand((a - 3 * b + sp.Rational(1, 5)) ** 5) - (a - 3 * b + sp.Rational(1, 5)) ** 5
        + sp.sqrt(2) * (sp.cos(a) * sp.sin(b) - sp.sin(b) * sp.cos(a)),
    ]
    r = sampled_residual(s, ident, sp.Integer(1) + a ** 2, points=8, seed=11)
    return repr((r.worst, r.where, r.values, r.used))
"""


def _fresh() -> str:
    code = SCRIPT + "\nprint(figures())\n"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT, check=True)
    return r.stdout.strip()


def test_sampled_residual_bits_do_not_depend_on_history() -> None:
    ns: dict[str, object] = {}
    exec(compile(SCRIPT, "<figures>", "exec"), ns)  # noqa: S102 - the test's own code, shared with the fresh process
    figures = ns["figures"]
    assert callable(figures)
    fresh = _fresh()
    # Put sympy's dummy counter just below a power of ten, at several offsets: the old
    # argument names changed their text order there (``_Dummy_999`` sorts after
    # ``_Dummy_1000``).  The counter only moves forward past names already used.
    count = int(sp.Dummy().name.removeprefix("Dummy_"))
    top = 1000
    while top - 20 <= count:
        top *= 10
    seen = set()
    try:
        for offset in range(1, 8):
            sp.Dummy._count = top - offset
            seen.add(figures())
    finally:
        sp.Dummy._count = top + 1000
    assert seen == {fresh}
    worst = eval(fresh)[0]  # noqa: S307 - repr of floats and tuples written above
    assert worst < 1e-25


#: Names of the printers' namespaces (mpmath, numpy, math), of sympy's dummies and
#: cse's temporaries, and of the helper's own scheme, as sympy symbols.
NAMES = "mpf sin math numpy mpmath Dummy _Dummy_7 x0 x1 _x1 _x0 _u0 e pi lambda".split()


@pytest.mark.parametrize(("modules", "cse"), [("mpmath", False), ("numpy", True)])
def test_declared_names_never_reach_generated_code(modules: str, cse: bool) -> None:
    syms = [sp.Symbol(n) for n in NAMES]
    mpf_, sin_, math_, numpy_, mpmath_, dummy, d7, x0, x1, ux1, ux0, u0, e_, pi_, lam = syms
    expr = (
        mpf_ * sp.sin(math_) + numpy_**2 - sp.exp(mpmath_) / dummy + sp.sqrt(d7) + x0 * x1
        + sp.Rational(1, 3) * ux1 - ux0 * u0 + sp.cos(e_) * pi_ + lam * sp.sin(x0 * x1)
    )  # fmt: skip
    vals = [0.5 + 0.25 * i for i in range(len(syms))]
    v = dict(zip(NAMES, vals, strict=True))
    # By hand from the values, with Python's math:
    want = (
        v["mpf"] * math.sin(v["math"]) + v["numpy"] ** 2 - math.exp(v["mpmath"]) / v["Dummy"]
        + math.sqrt(v["_Dummy_7"]) + v["x0"] * v["x1"] + v["_x1"] / 3 - v["_x0"] * v["_u0"]
        + math.cos(v["e"]) * v["pi"] + v["lambda"] * math.sin(v["x0"] * v["x1"])
    )  # fmt: skip
    fn = numeric_function(syms, [expr, sp.Matrix([[mpf_, dummy]])], modules=modules, cse=cse)
    with mpmath.workdps(30):
        got, row = fn(*[mpmath.mpf(x) if modules == "mpmath" else x for x in vals])
    assert float(got) == pytest.approx(want, rel=1e-14)
    assert np.array(row.tolist(), dtype=float).tolist() == [[v["mpf"], v["Dummy"]]]


def test_a_symbol_that_is_not_an_argument_stays_unbound() -> None:
    """A free ``pi`` that is no argument is not mpmath's pi: calling raises NameError."""
    x, pi_ = sp.symbols("x pi")
    fn = numeric_function([x], [x + pi_], modules="mpmath")
    with pytest.raises(NameError):
        fn(mpmath.mpf(1))


def test_a_pendubot_with_printer_names_checks_as_the_pendubot(tmp_path: Path) -> None:
    """The bundled Pendubot with q1 -> mpf, q2 -> Dummy, s -> x0, lam -> mpc, a1 -> matrix
    and c3 -> array gives the same --json, names mapped back, as the file itself."""
    renames = [("q1", "mpf"), ("q2", "Dummy"), ("s", "x0"), ("lam", "mpc"), ("a1", "matrix"), ("c3", "array")]
    text = PENDUBOT.read_text()
    i = text.index("coordinates:")
    body = text[i:]
    for a, b in renames:
        body = re.sub(rf"\b{a}\b", b, body)
    (tmp_path / "pendubot.yaml").write_text(text[:i] + body)

    def run(path: Path) -> tuple[int, dict[str, object]]:
        cmd = [sys.executable, "-m", "idapbc_cli", "check", str(path), "--json"]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=path.parent, check=False)
        out = r.stdout
        if path.parent == tmp_path:
            for a, b in renames:
                out = re.sub(rf"\b{b}\b", a, out)
        doc = json.loads(out)
        doc.pop("file")
        return r.returncode, doc

    assert run(tmp_path / "pendubot.yaml") == run(PENDUBOT)
