"""Derived invariants (``idapbc invariants FILE -o OUT``) through ``check --correct`` (issue 18).

The rule, derived here (docs/method.md states only its ingredients: functional equivalence in
"Invariants of (6)", alpha in "What to compute at q_d", the corrector in "The exactness
correction"):

* a derived invariant z' that is a function of the file's z near q_d has
  grad z'(q_d) = c grad z(q_d) with c = f'(z*), so alpha' = c^2 alpha;
* beta_C does not involve the invariants (C is the minimum-norm solution of skew(J_C) = 0,
  with J_C = M M_d^-1 (D + G C)), so C and beta_C are unchanged;
* hence k' alpha' + beta_C = (c^2 k') alpha + beta_C: each gain's bound is divided by c^2
  (for several gains, when each z'_i = f_i(z_i)), and the probe k' = 2 k*/c^2 gives the same
  V_dh Hessian, the same A_cl and the same max Re.

Acrobot: the file's z = q1 - mu q2 = q1 + q2/3; `invariants` derives 3 q1 + q2, so c = 3 and
the corrected bound 1050651/1000 becomes 116739/1000 (and the paper's 432621/200 becomes
48069/200). VTOL: both derived invariants have the file's gradients at q_d (c = 1), so the
bounds 1467576/393875 and 0 stay.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import sympy as sp
from oracle import build, correction
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
runner = CliRunner()
R = sp.Rational

# The corrected bounds of the files (tests/test_corrected_oracle.py pins them via the oracle).
FILE_BOUNDS = {"acrobot": {"k": R(1050651, 1000)}, "vtol": {"k1": R(1467576, 393875), "k2": R(0)}}
SCALE = {"acrobot": {"k": 3}, "vtol": {"k1": 1, "k2": 1}}


def _check(path: Path) -> dict:
    res = runner.invoke(app, ["check", str(path), "--correct", "--json"])
    assert res.exit_code == 0, res.stdout
    return json.loads(res.stdout)


@pytest.mark.parametrize("name", sorted(FILE_BOUNDS))
def test_derived_invariants_scale_the_corrected_bound_by_one_over_c_squared(name: str, tmp_path: Path) -> None:
    src = SYSTEMS / f"{name}.yaml"
    out = tmp_path / f"{name}_derived.yaml"
    res = runner.invoke(app, ["invariants", str(src), "-o", str(out)])
    assert res.exit_code == 0, res.stdout + res.stderr
    o_src, o_out = build(src), build(out)
    assert o_out.gains == o_src.gains
    # c per gain: grad z'(q_d) = c grad z(q_d).
    for g, z, z2 in zip(o_src.gains, o_src.grad_z, o_out.grad_z, strict=True):
        j = next(i for i in range(o_src.n) if z[i] != 0)
        c = z2[j] / z[j]
        assert z2 == c * z, (g, z, z2)
        assert c == SCALE[name][g]
    c_src, c_out = correction(o_src), correction(o_out)
    assert c_src.C == c_out.C and c_src.J_C == c_out.J_C  # C does not involve the invariants
    expect = {g: b / SCALE[name][g] ** 2 for g, b in FILE_BOUNDS[name].items()}
    assert c_src.bounds == FILE_BOUNDS[name] and c_out.bounds == expect
    # The CLI on OUT: same C and beta_C, bounds divided by c^2, the same corrected loop.
    d_src, d_out = _check(src)["correction"], _check(out)["correction"]
    assert d_out["C_exact"] == d_src["C_exact"] and d_out["beta"] == d_src["beta"]
    for g, b in expect.items():
        assert sp.Rational(d_out["bounds"][g]["exact"]) == b
    assert d_out["verdict"] == "pass"
    lin_src, lin_out = d_src["linearization"], d_out["linearization"]
    for g in expect:
        assert lin_out["gains"][g] * SCALE[name][g] ** 2 == pytest.approx(lin_src["gains"][g], rel=1e-15)
    assert lin_out["max_real_part"] == pytest.approx(lin_src["max_real_part"], rel=1e-9)


def test_acrobot_paper_bound_scales_too(tmp_path: Path) -> None:
    out = tmp_path / "acrobot_derived.yaml"
    assert runner.invoke(app, ["invariants", str(SYSTEMS / "acrobot.yaml"), "-o", str(out)]).exit_code == 0
    res = runner.invoke(app, ["check", str(out), "--json"])
    doc = json.loads(res.stdout)
    assert sp.Rational(doc["bounds"]["k"]["exact"]) == R(432621, 200) / 9 == R(48069, 200)
    assert doc["rho"] == pytest.approx(9 * 109 / 200, rel=1e-12)  # rho is linear in alpha
