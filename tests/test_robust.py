"""The perturbed plant under the nominal law (issue 20): box verdicts, margins, check's options.

Every expected figure comes from tests/oracle.py's :func:`oracle.perturbed_family`, a plain
sympy linearization of the plant (1) in its own momentum p_t, with the law (3) (minus
C (q - q_d)) built from the file's nominal values and fed p = M_nom M_t^-1 p_t.  The
package linearizes in (q, qdot) with numpy stacks (docs/method.md, "Robustness"): two
coordinate systems, two implementations.

The issue's figures (rounded) are reproduced on the files' own parameters.  Two of them need
a word:

* The Acrobot's "m2 +10%" is the physical mass of link 2 behind the lumped parameters the
  file's comment gives (m2 = 4, l1 = 3/4, lc2 = 1/2, I2 = 0, lc1 = 0, I1 = 7/4): c2..c5 scale
  by 1.1 and c1 = I1 + m2 l1^2 becomes 169/40.  No single c_i +10% gives +0.0052.
* The cart-pole file is normalised by m_p l^2 (M = [[1, b cos q1], [b cos q1, m3]],
  m3 = (m_p + M_c)/(m_p l^2)): both masses +10% leave m3, and so the file's plant, unchanged.
  A plant in physical units with all masses +10% is the file's plant with its input scaled by
  1/1.1 (the force is m_p l^2 u); that is the issue's +0.047.
"""

from __future__ import annotations

import json
import math
import re
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import oracle
import pytest
import sympy as sp
from typer.testing import CliRunner

import idapbc_cli as ip
from idapbc_cli.analysis import robust as rb
from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
R = sp.Rational


def path(name: str) -> str:
    return str(SYSTEMS / f"{name}.yaml")


#: The parameters each system's oracle leaves free (one sympy Jacobian per system).
FREE = {
    "acrobot": ("c1", "c2", "c3", "c4", "c5"),
    "pendubot": ("c1", "c2", "c3", "c4", "c5"),
    "cart_pole": ("M_c", "m_p"),
    "inertia_wheel": ("I1", "I2", "m3"),
    "cable_robot": ("m",),
}


@cache
def family(name: str) -> Any:
    """The oracle's perturbed loop of the corrected design at its probe (twice the corrected bound)."""
    names = FREE[name]
    o = oracle.build(path(name))
    c = oracle.correction(o)
    return oracle.perturbed_family(path(name), c.probe(o), c.C, names), c.probe(o)


def run(*args: object) -> tuple[int, str, str]:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


# --------------------------------------------------------------------------- the issue's findings

ACROBOT_M2 = {"c1": R(169, 40), "c2": R(11, 10), "c3": R(33, 20), "c4": R(33, 10), "c5": R(22, 10)}

FINDINGS = [
    # system, --perturb texts, --actuator-gain, oracle values, oracle actuator, issue figure
    ("acrobot", [f"{k}={v}" for k, v in ACROBOT_M2.items()], None, ACROBOT_M2, None, 0.0052),
    ("cart_pole", ["M_c=+10%"], None, {"M_c": R(33, 10)}, None, 0.023),
    ("cart_pole", [], "10/11", {}, [R(10, 11)], 0.047),
    ("pendubot", [], "0.8", {}, [R(4, 5)], 0.70),
    ("acrobot", [], "0.8", {}, [R(4, 5)], 0.66),
    ("cart_pole", [], "0.8", {}, [R(4, 5)], 0.70),
]


@pytest.mark.parametrize(("name", "perturb", "act", "values", "lam", "issue"), FINDINGS)
def test_the_issues_findings_against_the_oracle(
    name: str, perturb: list[str], act: str | None, values: dict[str, Any], lam: Any, issue: float
) -> None:
    at, gains = family(name)
    expected = at(values, lam).max_re
    r = ip.check(path(name), correct=True, perturb=perturb or None, actuator_gain=act, margins=False)
    used = r.correction.linearization.gains
    assert set(used) == set(gains) and all(math.isclose(used[g], float(gains[g]), rel_tol=1e-14) for g in gains)
    box = r.robustness.box
    assert box.points == 1 and box.vertices == 1  # every range is one value
    assert math.isclose(box.worst_max_re, expected, rel_tol=1e-7, abs_tol=1e-10)
    # the issue's rounded figure (two significant digits)
    assert abs(expected - issue) <= 0.51 * 10 ** (math.floor(math.log10(issue)) - 1)
    assert box.passed is False and r.robust_passed is False
    assert r.verdict.value == "pass"  # the nominal verdict is unchanged


def test_cart_pole_all_masses_leave_the_normalised_plant_unchanged() -> None:
    at, _ = family("cart_pole")
    nominal = at({}).max_re
    both = at({"M_c": R(33, 10), "m_p": R(11, 10)}).max_re
    assert math.isclose(both, nominal, rel_tol=1e-12)  # m3 = (m_p + M_c)/(m_p l^2) unchanged
    r = ip.check(path("cart_pole"), correct=True, perturb=["M_c=+10%", "m_p=+10%"], margins=False)
    assert math.isclose(r.robustness.box.worst_max_re, nominal, rel_tol=1e-7)


def _nominal(name: str, p: str) -> sp.Expr:
    return oracle._load(path(name), None)[3][sp.Symbol(p)]


def test_pendubot_stable_within_ten_percent_of_each_parameter() -> None:
    """Each lumped parameter alone, +-10% (the file gives no physical masses behind them)."""
    r = ip.check(path("pendubot"), correct=True)
    m = r.robustness.margins
    assert m.smallest_param is not None and m.smallest_param.smallest > 0.1
    at, _ = family("pendubot")
    for p in FREE["pendubot"]:
        for f in (R(9, 10), R(11, 10)):
            assert at({p: _nominal("pendubot", p) * f}).max_re < 0, (p, f)


def test_inertia_wheel_stable_on_the_whole_ten_percent_box() -> None:
    names = FREE["inertia_wheel"]
    r = ip.check(path("inertia_wheel"), correct=True, perturb=[f"{p}=-10%:+10%" for p in names], samples=256, margins=False)
    box = r.robustness.box
    assert box.passed and box.vertices == 8 and box.points == 8 + 256
    at, _ = family("inertia_wheel")
    worst = -math.inf
    for corner in np.ndindex(2, 2, 2):
        vals = {p: _nominal("inertia_wheel", p) * (R(9, 10) if s == 0 else R(11, 10)) for p, s in zip(names, corner, strict=True)}
        worst = max(worst, at(vals).max_re)
    assert worst < 0  # the oracle: every vertex hurwitz
    assert box.worst_max_re >= worst - 1e-9  # the package's worst over more points is no better


def test_pendubot_joint_box_of_lumped_parameters_is_not_robust() -> None:
    """All five lumped parameters at once may leave every physical pendubot: the box fails."""
    names = FREE["pendubot"]
    r = ip.check(path("pendubot"), correct=True, perturb=[f"{p}=-10%:+10%" for p in names], samples=0, margins=False)
    box = r.robustness.box
    at, _ = family("pendubot")
    worst = box.worst_at
    assert not box.passed and box.points == 32
    assert math.isclose(at({p: sp.nsimplify(worst[p]) for p in names}).max_re, box.worst_max_re, rel_tol=1e-7)


# --------------------------------------------------------------------------- margins


def test_margins_of_the_corrected_designs_bracket_the_oracle() -> None:
    r = ip.check(path("cart_pole"), correct=True)
    m = r.robustness.margins
    rows = {p.name: p for p in m.params}
    assert set(rows) == {"M_c", "g", "l", "m_p"}  # the physical parameters of M, V, G
    at, _ = family("cart_pole")
    up = rows["M_c"].up
    assert up is not None and 0 < up < 0.1
    assert at({"M_c": 3 * (1 + sp.nsimplify(up) * R(999, 1000))}).max_re < 0
    assert at({"M_c": 3 * (1 + sp.nsimplify(up) * R(1001, 1000))}).max_re > 0
    lo = sp.nsimplify(m.gain_lo)
    assert at({}, [lo * R(1001, 1000)]).max_re < 0 < at({}, [lo * R(999, 1000)]).max_re
    assert m.gain_hi is None  # hurwitz up to the end of the search (10)
    assert any(w.code == "fragile" for w in r.warnings)


def test_acrobot_margins_bracket_the_oracle() -> None:
    r = ip.check(path("acrobot"), correct=True)
    m = r.robustness.margins
    at, _ = family("acrobot")
    c2 = {p.name: p for p in m.params}["c2"].up
    assert c2 is not None
    assert at({"c2": 1 + sp.nsimplify(c2) * R(999, 1000)}).max_re < 0 < at({"c2": 1 + sp.nsimplify(c2) * R(1001, 1000)}).max_re
    hi = sp.nsimplify(m.gain_hi)
    assert at({}, [hi * R(999, 1000)]).max_re < 0 < at({}, [hi * R(1001, 1000)]).max_re


def test_fragile_threshold_is_settable() -> None:
    loose = ip.check(path("inertia_wheel"), correct=True)
    assert not any(w.code == "fragile" for w in loose.warnings)
    smallest = min(loose.robustness.margins.gain_margin, loose.robustness.margins.smallest_param.smallest)
    strict = ip.check(path("inertia_wheel"), correct=True, fragile_threshold=smallest * 1.01)
    assert any(w.code == "fragile" for w in strict.warnings)


@pytest.mark.parametrize("name", ["acrobot", "ball_beam", "cart_pole", "inertia_wheel", "pendubot", "vtol"])
def test_nominal_plant_reproduces_check_linearization(name: str) -> None:
    """The (q, qdot) linearization of the nominal plant is A_cl's loop: margins are measured, no note."""
    r = ip.check(path(name), correct=True)
    assert r.robustness is not None and r.robustness.note is None and r.robustness.margins is not None
    model = rb.compile_loop(ip.load(path(name)))
    C = np.array(r.correction.correction.C.evalf(30).tolist(), dtype=float)
    d = rb.Design.one(model, r.correction.linearization.gains, ip.load(path(name)).kv_floats(), C)
    st = rb.closed_loops(model, d, model.nominal[None], np.ones((1, model.m)))
    ev = np.sort_complex(np.linalg.eigvals(st.A[0, 0]))
    ref = np.sort_complex(np.array(r.correction.linearization.eigenvalues))
    assert np.allclose(ev, ref, rtol=1e-7, atol=1e-9)


def test_marginal_design_has_no_margins() -> None:
    r = ip.check(path("cable_robot"), correct=True)
    assert r.robustness.margins is None and "not hurwitz" in r.robustness.note


# --------------------------------------------------------------------------- moving equilibrium


def test_the_equilibrium_moves_and_is_found_by_newton() -> None:
    """The cable robot holds its weight: a heavier mass and a weaker actuator move q* off q_d."""
    r = ip.check(path("cable_robot"), correct=True, perturb=["m=+10%"], actuator_gain="0.9", margins=False)
    box = r.robustness.box
    at, _ = family("cable_robot")
    ref = at({"m": R(11, 10)}, [R(9, 10), R(9, 10)])
    qd = np.array([1.0, -1.0, 0.0])
    offset = float(np.linalg.norm(np.array([float(v) for v in ref.q_star]) - qd))
    assert offset > 0.05
    assert math.isclose(box.max_offset, offset, rel_tol=1e-9)
    assert box.no_equilibrium == 0
    assert math.isclose(box.worst_max_re, ref.max_re, abs_tol=1e-9)


# --------------------------------------------------------------------------- options, output, errors


def test_check_text_json_and_exit_codes() -> None:
    code, out, _ = run("check", "--correct", path("cart_pole"), "--perturb", "M_c=-10%:+10%", "--samples", "64")
    assert code == 0  # the nominal verdict and its exit code stay
    assert "robust: fail" in out and "first unstable below" in out
    code, out, _ = run("check", "--correct", path("cart_pole"), "--perturb", "M_c=-10%:+10%", "--samples", "64", "--require-robust")
    assert code == 1 and "--require-robust" in out
    code, out, _ = run("check", "--correct", path("inertia_wheel"), "--perturb", "I1=-10%:+10%", "--samples", "64", "--json")
    doc = json.loads(out)
    assert code == 0 and doc["robustness"]["box"]["verdict"] == "pass"
    assert doc["robustness"]["box"]["points"] == 66 and doc["robustness"]["margins"]["fragile"] is False
    code, out, _ = run("check", path("pendubot"), "--json")  # the paper's design: unstable, no margins
    doc = json.loads(out)
    assert doc["robustness"]["margins"] is None and doc["robustness"]["box"] is None


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--perturb", "nope=+10%"], "unknown parameter 'nope'"),
        (["--perturb", "a1=+10%"], "does not enter M, V or G"),
        (["--perturb", "M_c=+10%:2"], "mixes a relative"),
        (["--perturb", "M_c=3:2"], "lower end is above"),
        (["--perturb", "M_c=abc"], "is not a number"),
        (["--actuator-gain", "2=0.8:1.2"], "input 2 does not exist"),
        (["--actuator-gain", "-1:1"], "not negative"),
        (["--fragile-threshold", "300%"], "from 0 to 100%"),
    ],
)
def test_bad_options_exit_2_named(args: list[str], words: str) -> None:
    code, out, err = run("check", "--correct", path("cart_pole"), *args)
    assert code == 2 and words in err and "Traceback" not in err + out


def test_sampling_is_deterministic() -> None:
    a = ip.check(path("acrobot"), correct=True, perturb={"c1": "-10%:+10%", "c5": (1.8, 2.2)}, actuator_gain=(0.9, 1.1), samples=128)
    b = ip.check(path("acrobot"), correct=True, perturb={"c1": "-10%:+10%", "c5": (1.8, 2.2)}, actuator_gain=(0.9, 1.1), samples=128)
    assert a.robustness.as_dict() == b.robustness.as_dict()
    assert a.robustness.box.points == 8 + 128


def test_parsers() -> None:
    r = rb.parse_perturb("M_c=-10%:+10%")
    assert (r.lo, r.hi, r.relative) == (-0.1, 0.1, True) and r.absolute(3.0) == pytest.approx((2.7, 3.3))
    r = rb.parse_perturb("M_c=33/10")
    assert (r.lo, r.hi, r.relative) == (3.3, 3.3, False)
    a = rb.parse_actuator("2=-20%:+20%")
    assert (a.index, a.lo, a.hi) == (1, 0.8, 1.2)
    assert rb.parse_threshold("5%") == 0.05 and rb.parse_threshold(0.2) == 0.2


# --------------------------------------------------------------------------- sweep


def test_sweep_perturb_agrees_with_check_at_each_gain() -> None:
    """sweep --perturb judges each point's design on the same sampled box as check does."""
    cols = ip.sweep(path("cart_pole"), {"k": [400.0, 800.0]}, correct=True, perturb=["M_c=-5%:+5%"], samples=32)
    assert list(cols["robust"]) == [True, True]
    for k, worst in zip(cols["k"], cols["robust_worst_max_re"], strict=True):
        r = ip.check(path("cart_pole"), {"k": float(k)}, correct=True, perturb=["M_c=-5%:+5%"], samples=32, margins=False)
        assert math.isclose(worst, r.robustness.box.worst_max_re, rel_tol=1e-9)


def test_sweep_perturb_refuses_swept_parameters() -> None:
    code, _, err = run("sweep", path("pendubot"), "--grid", "X0=26:28:3", "--perturb", "c1=+1%")
    assert code == 2 and "only gains may be swept" in err


def test_population_of_designs_for_tune() -> None:
    """A population of gains x the box: worst decay rate (figures' rule) = -worst max Re, row by row."""
    system = ip.load(path("cart_pole"))
    r = ip.check(system, correct=True, margins=False)
    model = rb.compile_loop(system, perturb=["M_c"])
    box = rb.Box((rb.parse_perturb("M_c=-5%:+5%"),), (), 16)
    theta, lam, _ = rb.box_points(model, box)
    C = np.array(r.correction.correction.C.evalf(30).tolist(), dtype=float)
    ks = np.array([[400.0], [82404 / 125], [1200.0]])  # the middle one is the probe, the oracle's gain
    design = rb.Design(ks, np.ones((3, 1, 1)), np.repeat(C[None], 3, axis=0))
    worst, at = rb.worst_max_re(model, design, theta, lam)
    sigma, at2, found = rb.worst_decay_rate(model, design, theta, lam)
    assert found.all() and np.array_equal(at, at2) and np.allclose(sigma, -worst, rtol=0, atol=0)
    for i, k in enumerate(ks[:, 0]):
        one = rb.evaluate_box(model, rb.Design.one(model, {"k": k}, [[1.0]], C), box)
        assert one.worst_max_re == worst[i]
    at_oracle, _ = family("cart_pole")
    j = int(at[1])
    mc = sp.Rational(theta[j, model.params.index("M_c")])  # the exact double of the worst sample
    assert math.isclose(at_oracle({"M_c": mc}).max_re, worst[1], rel_tol=1e-7)


def test_markdown_report_and_jupyter_show_the_margins() -> None:
    r = ip.check(path("cart_pole"), correct=True, perturb=["M_c=+10%"])
    md = r._repr_markdown_()
    assert md.startswith("## cart_pole")
    assert "### Robustness" in md and "| M_c | 3 |" in md and "**fragile**" in md and "robust: fail" in md
    text = str(r)
    assert "robust: fail" in text and "first unstable below" in text


def test_jupyter_markdown_in_a_fresh_process() -> None:
    """ip.check's result renders its markdown with only ``import idapbc_cli`` (the report registers it)."""
    import subprocess
    import sys

    code = f"import idapbc_cli as ip; r = ip.check({path('pendubot')!r}, margins=False); print(r._repr_markdown_()[:14])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    assert out.startswith("## pendubot")


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"perturb": "M_c=+10%"}, "not one string"),
        ({"perturb": {"M_c": (1, 2, 3)}}, "expected 'LO:HI' or (lo, hi)"),
        ({"actuator_gain": {"3": "0.8:1.2"}}, "input 3 does not exist"),
        ({"samples": -1}, "samples=-1"),
        ({"fragile_threshold": 2.0}, "from 0 to 100%"),
    ],
)
def test_api_refuses_bad_robustness_arguments(kwargs: dict[str, Any], words: str) -> None:
    with pytest.raises(ip.IdapbcError, match=re.escape(words)):
        ip.check(path("cart_pole"), correct=True, **kwargs)
