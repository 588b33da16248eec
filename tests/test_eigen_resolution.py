"""Printed eigenvalues are those of A_cl, also when A_cl is badly scaled (issue 23, "Eigenvalues").

The design: M = M_d = eps Ms with eps = 1e-180, Ms = [[2, 1], [1, 1]], G = e1, V = -g cos(q2)
(g = 981/100), z = q1 (it solves (6): G_perp M_d M^-1 = G_perp = [0, 1]), k = 5, Kv = 1.
With M_d = M the closed loop linearizes to ``s^2 M + s G Kv G^T + H = 0`` with the
Hessian H = diag(k, g) of V_d at q_d, so by hand its characteristic polynomial is

    det [[2 eps s^2 + s + 5, eps s^2], [eps s^2, eps s^2 + g]]
      = eps^2 s^4 + eps s^3 + eps (2 g + 5) s^2 + g s + 5 g,

whose roots are found here with mpmath's polyroots at 400 digits (not with the tool's
eigen-solver): -1e180, -5 and -g/2 +- 3.132e90 i.  At 50 digits the eigen-solver knows
each eigenvalue only to about 1e-50 ||A_cl|| = 1e130, which printed 0, 0, 0, 0.
"""

from __future__ import annotations

import json
from pathlib import Path

import mpmath
import pytest
from typer.testing import CliRunner

from idapbc_cli.cli import app

DESIGN = """\
name: tiny
description: M = M_d = 1e-180 [[2, 1], [1, 1]]
source: tests/test_eigen_resolution.py (hand derivation)
coordinates: [q1, q2]
parameters:
  g: "981/100"
  e: "(1/10**60)**3"
M: [["2*e", "e"], ["e", "e"]]
V: "-g*cos(q2)"
G: [[1], [0]]
Md: [["2*e", "e"], ["e", "e"]]
invariants:
  - {expr: "q1", gain: k}
equilibrium: {q1: 0, q2: 0}
gains: {k: 5}
"""


def _roots() -> list[complex]:
    with mpmath.workdps(400):
        eps, g = mpmath.mpf(10) ** -180, mpmath.mpf(981) / 100
        roots = mpmath.polyroots([eps**2, eps, eps * (2 * g + 5), g, 5 * g], maxsteps=2000, extraprec=2000)
        return sorted((complex(z) for z in roots), key=lambda z: (z.real, z.imag), reverse=True)


def test_the_eigenvalues_of_a_badly_scaled_A_cl_are_resolved(tmp_path: Path) -> None:
    f = tmp_path / "tiny.yaml"
    f.write_text(DESIGN)
    r = CliRunner().invoke(app, ["check", str(f), "--json"])
    assert r.exit_code == 0, r.output
    lin = json.loads(r.stdout)["linearization"]
    got = [complex(re, im) for re, im in lin["eigenvalues"]]
    want = _roots()
    assert [w.real for w in want] == pytest.approx([-4.905, -4.905, -5.0, -1e180], rel=1e-12)
    for z, w in zip(got, want, strict=True):
        assert z.real == pytest.approx(w.real, rel=1e-12)
        assert z.imag == pytest.approx(w.imag, rel=1e-12, abs=1e-30)
    assert lin["max_real_part"] == pytest.approx(-4.905, rel=1e-12) and lin["verdict"] == "hurwitz"
    text = CliRunner().invoke(app, ["check", str(f)]).stdout
    assert "  eigenvalues: -4.905 + 3.132e+90i, -4.905 - 3.132e+90i, -5, -1e+180" in text


def test_a_real_eigenvalue_prints_no_imaginary_rounding() -> None:
    """The eigenvalues of a real A_cl are real or come in conjugate pairs.  The corrected
    n - m = 2 fixture's A_cl has two real eigenvalues, which printed with the 50-digit
    solver's imaginary rounding (-1.612 + 1.861e-50i, with no conjugate) in the JSON and
    the text; the zero band applies to imaginary parts as in the resolved spectrum."""
    root = Path(__file__).resolve().parent
    r = CliRunner().invoke(app, ["check", str(root / "data" / "coupled_4dof_corrected.yaml"), "--correct", "--json"])
    assert r.exit_code == 0, r.output
    lin = json.loads(r.stdout)["correction"]["linearization"]
    eig = [complex(re, im) for re, im in lin["eigenvalues"]]
    assert len(eig) == 8
    unpaired = [z for z in eig if z.imag != 0 and not any(w == z.conjugate() for w in eig)]
    assert unpaired == []
    assert sum(1 for z in eig if z.imag == 0) == 2
