"""Taking solver digits and float noise out of golden files (used by test_render, test_report).

* :func:`hand_solver_patch` replaces the numerical solver call (``lmi._call_solver``, the
  seam lmi.py provides for tests) by the optimum of the cable robot's LMI derived by hand;
* :func:`quiet` shows the PDE residuals that are float noise (asserted < 1e-25) as "< 1e-25";
* :func:`round_floats` rounds the floats of a JSON document to 12 significant digits.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from idapbc_cli.analysis import lmi
from idapbc_cli.analysis.check import CheckResult

# Scaled cable-robot LMI (lmi.py divides alpha_i by |alpha_i| and everything by
# s = |beta| = 9.81): C = diag(g1, g2, 1) >= (eps/s) I with eps/s = 1e-6, so the least
# gains are g1 = g2 = 1e-6, i.e. k1 = 9.81e-6 and k2 = 9.81e-6/4 = 2.4525e-6.
CABLE_SCALED_OPTIMUM = 1e-6
CABLE_OPTIMUM = (9.81e-6, 9.81e-6 / 4)


def hand_solver(problem: Any, solver: str) -> str:
    """Stand-in for Clarabel on the cable robot's min-gain LMI: the optimum derived by hand."""
    (g,) = [v for v in problem.variables() if v.name() == "g"]
    g.value = np.full(g.shape, CABLE_SCALED_OPTIMUM)
    return "optimal"


RESIDUAL = re.compile(r"(max relative residual )(\d(?:\.\d+)?e-\d+)")


def quiet(r: CheckResult) -> CheckResult:
    """The result with its float-noise PDE residuals (checked < 1e-25) shown as "< 1e-25"."""
    checks = []
    for c in r.checks:
        m = RESIDUAL.search(c.detail)
        if m:
            assert float(m.group(2)) < 1e-25, c.detail
            c = replace(c, detail=RESIDUAL.sub(r"\g<1>< 1e-25", c.detail))
        checks.append(c)
    return replace(r, checks=tuple(checks))


def round_floats(x: Any) -> Any:
    """Floats to 12 significant digits, recursively (e.g. -0.5000000000000001 -> -0.5)."""
    if isinstance(x, float):
        return float(f"{x:.12g}")
    if isinstance(x, list):
        return [round_floats(v) for v in x]
    if isinstance(x, dict):
        return {k: round_floats(v) for k, v in x.items()}
    return x


@contextmanager
def hand_solver_patch() -> Iterator[None]:
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(lmi, "_call_solver", hand_solver)
        yield
