"""The law's domain (idapbc_cli.analysis.domain) against hand-derived figures, and its guards.

Hand derivations (the figures asserted below):

* Pendubot (systems/pendubot.yaml): z = q1 - (delta1/delta4) log(sec q2 + tan q2) - ...
  has sec q2 and tan q2, whose poles are at cos q2 = 0; M, V and M_d^-1 are smooth
  in q1 and z is linear in q1.  From q_d = (0, 0): |q2| < pi/2, q1 unbounded.  The
  corrected law u - C (q - q_d) adds a constant C: the same domain.
* Cart-pole (systems/cart_pole.yaml, b = 2, b1 = -10, a1 = 1, m3 = 16, sq = 12): the
  log argument of z is N/D with N = b b1 + a1 m3 cos q1 + sq sin q1 = -20 + 16 cos q1
  + 12 sin q1 = -20 (1 - cos(q1 - phi)), phi = atan(3/4) = acos(4/5), so N <= 0 with
  N = 0 only at q1 = phi; and D = a1 m3 + b b1 cos q1 = 16 - 20 cos q1 < 0 exactly
  for |q1| < acos(4/5).  So N/D > 0 on |q1| < acos(4/5): at +acos(4/5) the argument
  tends to 0 (log -> -inf), at -acos(4/5) D vanishes with N = -14.4 (log -> +inf), and
  beyond either N/D < 0.  The interval is (-acos(4/5), acos(4/5)), 0.6435011087932844.
"""

from __future__ import annotations

import ctypes
import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from exported import CC, build_c, import_python

from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
from idapbc_cli.analysis.domain import BoxStatus, Kind, LawDomain, law_domain
from idapbc_cli.analysis.region import Divergence, Outcome, integrate_starts
from idapbc_cli.analysis.simulate import compile_field
from idapbc_cli.design.controller import ControllerCode, Lang, default_gains, generate_controller
from idapbc_cli.output.render import check_dict

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
ACOS45 = math.acos(0.8)


@cache
def _domain(name: str) -> LawDomain:
    return law_domain(load_system(SYSTEMS / f"{name}.yaml"))


def _axis(d: LawDomain, name: str):  # noqa: ANN202
    return next(a for a in d.axes if a.coordinate == name)


def test_pendubot_law_is_defined_for_abs_q2_below_pi_over_2() -> None:
    d = _domain("pendubot")
    q1, q2 = _axis(d, "q1"), _axis(d, "q2")
    assert not q1.lo.found and not q1.hi.found
    assert q2.lo.exact == str(-sp.pi / 2) and q2.hi.exact == str(sp.pi / 2)
    assert q2.lo.value == -math.pi / 2 and q2.hi.value == math.pi / 2
    for b in (q2.lo, q2.hi):
        assert b.reasons[0].kind is Kind.TRIG_POLE and b.reasons[0].term == "z_1"
        assert b.reasons[0].describe == "sec pole of z_1: cos(q2) = 0"
    assert d.box_status is BoxStatus.CLEAN and d.box_scale == 1.0
    assert d.box() == ((-math.inf, math.inf), (-math.pi / 2, math.pi / 2))


def test_cart_pole_law_needs_abs_q1_below_acos_4_5() -> None:
    d = _domain("cart_pole")
    q1, q2 = _axis(d, "q1"), _axis(d, "q2")
    assert not q2.lo.found and not q2.hi.found
    assert q1.lo.exact == str(-sp.acos(sp.Rational(4, 5))) and q1.hi.exact == str(sp.acos(sp.Rational(4, 5)))
    assert q1.hi.value == pytest.approx(ACOS45, rel=1e-15) and q1.lo.value == pytest.approx(-ACOS45, rel=1e-15)
    assert ACOS45 == pytest.approx(math.atan(0.75), rel=1e-15) and round(ACOS45, 4) == 0.6435
    kinds = {r.kind for r in q1.lo.reasons}
    assert {Kind.LOG, Kind.DENOMINATOR} <= kinds  # -acos(4/5): D = 0 and N/D changes sign
    assert q1.hi.reasons[0].kind is Kind.LOG  # +acos(4/5): N/D -> 0+
    # the log argument itself, evaluated here independently: positive inside, negative beyond
    arg = lambda x: (-20 + 16 * math.cos(x) + 12 * math.sin(x)) / (16 - 20 * math.cos(x))  # noqa: E731
    for x in (-ACOS45 + 1e-6, 0.3, ACOS45 - 1e-6):
        assert arg(x) > 0
    for x in (-ACOS45 - 1e-6, ACOS45 + 1e-6):
        assert arg(x) < 0


def test_cable_robot_law_needs_y_below_the_anchors() -> None:
    # systems/cable_robot.yaml, q_d = (1, -1, 0), b = 2: on the y axis (x = 1, z = 0) the columns
    # of G are (1, y, 0)/l1 and (-1, y, 0)/l2 with l1 = l2 = sqrt(1 + y^2); their cross product
    # is (0, 0, 2 y), so det G^T G = 4 y^2/(1 + y^2)^2: a double root at y = 0 (both cables
    # horizontal), where (G^T G)^-1 of the law does not exist.  Nothing else on the axes.
    d = _domain("cable_robot")
    y = _axis(d, "y")
    assert (y.hi.value, y.hi.exact) == (0.0, "0") and y.hi.reasons[0].kind is Kind.GTG_SINGULAR
    assert not y.lo.found
    assert not any(b.found for a in d.axes if a.coordinate != "y" for b in (a.lo, a.hi))


def test_bundled_designs_without_edges() -> None:
    # acrobot, inertia wheel: constant M_d and polynomial/trig terms with no pole;
    # ball and beam: M = diag(1, L^2 + q1^2) > 0, det M_d^-1 = lam phi exp(-kap^2 q1^2) > 0.
    for name in ("acrobot", "inertia_wheel", "ball_beam"):
        d = _domain(name)
        assert not d.bounded, name
        assert d.box_status is BoxStatus.CLEAN


def test_vtol_law_needs_abs_q3_below_acos_3_5() -> None:
    # systems/vtol.yaml: the log arguments of z_1 and z_2 have m13 cos q3 - eps m33 as a
    # denominator (z_1) and as the argument (z_2); it vanishes at cos q3 = eps m33/m13 = 3/5.
    d = _domain("vtol")
    q3 = _axis(d, "q3")
    assert q3.hi.exact == "acos(3/5)" and q3.lo.exact == "-acos(3/5)"
    assert q3.hi.value == pytest.approx(math.acos(0.6), rel=1e-15)


def _variant(tmp_path: Path, extra: str, name: str = "variant") -> Path:
    text = (SYSTEMS / "inertia_wheel.yaml").read_text()
    assert 'expr: "q2 + gam1*q1"' in text
    path = tmp_path / f"{name}.yaml"
    path.write_text(text.replace('expr: "q2 + gam1*q1"', f'expr: "q2 + gam1*q1 + ({extra})/1000"'))
    return path


def test_log_and_sqrt_arguments_give_exact_edges(tmp_path: Path) -> None:
    # log(q1 + 1) needs q1 > -1; sqrt(2 - q1) needs q1 <= 2 (its derivative: q1 < 2).
    d = law_domain(load_system(_variant(tmp_path, "log(q1 + 1) + sqrt(2 - q1)")))
    q1 = _axis(d, "q1")
    assert (q1.lo.value, q1.lo.exact) == (-1.0, "-1") and q1.lo.reasons[0].kind is Kind.LOG
    assert (q1.hi.value, q1.hi.exact) == (2.0, "2") and q1.hi.reasons[0].kind is Kind.ROOT
    assert not _axis(d, "q2").lo.found


def test_a_denominator_that_touches_zero_without_changing_sign_is_an_edge(tmp_path: Path) -> None:
    # 1 + cos(q1 - 1/3) >= 0 vanishes (a double root) at q1 = 1/3 +- pi; no grid point lands there.
    d = law_domain(load_system(_variant(tmp_path, "1/(1 + cos(q1 - 1/3))")))
    q1 = _axis(d, "q1")
    assert q1.hi.value == pytest.approx(1 / 3 + math.pi, abs=1e-7)
    assert q1.lo.value == pytest.approx(1 / 3 - math.pi, abs=1e-7)
    assert q1.hi.reasons[0].kind is Kind.DENOMINATOR


def test_md_losing_positive_definiteness_is_an_edge(tmp_path: Path) -> None:
    # M_d = [[a1, a2], [a2, a3 - q1^2]] with a1 = 1, a2 = -2, a3 = 5 (systems/inertia_wheel.yaml):
    # det M_d = a1 (a3 - q1^2) - a2^2 = 1 - q1^2, zero at q1 = +-1, where the law's solve with
    # M_d is singular and M_d stops being positive definite.
    text = (SYSTEMS / "inertia_wheel.yaml").read_text()
    assert 'Md: [["a1", "a2"], ["a2", "a3"]]' in text
    path = tmp_path / "md_edge.yaml"
    path.write_text(text.replace('Md: [["a1", "a2"], ["a2", "a3"]]', 'Md: [["a1", "a2"], ["a2", "a3 - q1**2"]]'))
    d = law_domain(load_system(path))
    q1 = _axis(d, "q1")
    assert (q1.lo.exact, q1.hi.exact) == ("-1", "1") and (q1.lo.value, q1.hi.value) == (-1.0, 1.0)
    for b in (q1.lo, q1.hi):
        assert b.reasons[0].kind is Kind.MD_SINGULAR and b.reasons[0].describe == "M_d singular: det M_d = 0"
    assert not _axis(d, "q2").lo.found


def test_an_off_axis_singularity_shrinks_the_box(tmp_path: Path) -> None:
    # log(2 - q1*q2): defined on both axes (q1 q2 = 0) but not where q1 q2 >= 2, which the
    # axis scans cannot see; the sample of the box (+-2 pi on each axis) finds it.
    d = law_domain(load_system(_variant(tmp_path, "log(2 - q1*q2)")))
    assert not d.bounded
    assert d.box_status is BoxStatus.SHRUNK and d.off_axis is not None
    assert d.off_axis[0] * d.off_axis[1] >= 2
    # the shrunk box's corners: s^2 (2 pi)^2 < 2 (hand figure), so they are inside the domain
    s = d.box_scale
    assert (s * 2 * math.pi) ** 2 < 2
    lo, hi = zip(*d.box(), strict=True)
    assert hi[0] * hi[1] < 2 and lo[0] * lo[1] < 2


def test_check_prints_the_domain_and_the_corrected_law_has_the_same(tmp_path: Path) -> None:
    s = load_system(SYSTEMS / "pendubot.yaml")
    plain = check_system(s, CheckOptions())
    corrected = check_system(s, CheckOptions(correct=True))
    assert plain.domain is not None and plain.domain == corrected.domain
    assert "-pi/2 (-1.5708) < q2 < pi/2 (1.5708)" in str(corrected)
    j = check_dict(corrected, exit_code=0)["domain"]
    assert j["box"][1] == {"coordinate": "q2", "q_d": 0.0, "lo": -math.pi / 2, "hi": math.pi / 2}
    assert j["box"][0]["lo"] is None and j["axes"][1]["hi"]["exact"] == "pi/2"
    import idapbc_cli.output.report  # noqa: F401  (registers the markdown of Jupyter's hook)

    md = corrected._repr_markdown_()
    assert "### The law's domain" in md and "-pi/2 (-1.5708) < q2 < pi/2 (1.5708)" in md
    assert check_system(s, CheckOptions(theorem_only=True)).domain is None


def _export(name: str, lang: Lang, corrected: bool = False) -> ControllerCode:
    s = load_system(SYSTEMS / f"{name}.yaml")
    gains = default_gains(s, {})
    C = np.random.default_rng(3).normal(size=(s.m, s.n)) if corrected else None
    return generate_controller(s, gains, correction=C, lang=lang)


@pytest.mark.parametrize("corrected", [False, True], ids=["plain", "corrected"])
def test_python_export_raises_outside_the_cart_pole_domain_and_agrees_inside(corrected: bool, tmp_path: Path) -> None:
    code = _export("cart_pole", Lang.PYTHON, corrected)
    mod = import_python(code, tmp_path, f"cp_{corrected}")
    s = load_system(SYSTEMS / "cart_pole.yaml")
    field = compile_field(s, dict(code.gains), correction=None if code.correction is None else np.array(code.correction))
    p = np.array([0.1, -0.2])
    for q1 in (-ACOS45 + 1e-3, -0.3, 0.5, ACOS45 - 1e-3):
        q = np.array([q1, 0.4])
        ref = field.evaluate(np.concatenate([q, p]))[1]
        assert np.allclose(mod.u(q, p), ref, rtol=1e-12, atol=0)
    # Before the guard, the export returned nan here (the log of a negative number).
    for q1 in (ACOS45 + 1e-3, -ACOS45 - 1e-3, 1.0, float("nan")):
        with pytest.raises(mod.OutsideDomainError, match="q1 = .* is outside the law's domain"):
            mod.u([q1, 0.0], p)
    assert issubclass(mod.OutsideDomainError, ValueError)
    assert mod.DOMAIN_HI[0] == pytest.approx(ACOS45, rel=1e-15) and mod.DOMAIN_HI[1] == math.inf


def test_python_export_of_the_pendubot_raises_beyond_pi_over_2(tmp_path: Path) -> None:
    mod = import_python(_export("pendubot", Lang.PYTHON, corrected=True), tmp_path, "pend")
    assert np.all(np.isfinite(mod.u([0.2, 1.5], [0.0, 0.0])))
    with pytest.raises(ValueError, match=r"q2 = 1\.6 is outside the law's domain"):
        mod.u([0.2, 1.6], [0.0, 0.0])


@pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
def test_c_export_returns_a_status_outside_the_cart_pole_domain(tmp_path: Path) -> None:
    code = _export("cart_pole", Lang.C)
    assert code.header is not None
    lib = build_c(code, tmp_path)
    fn = lib.cart_pole_u
    fn.restype = ctypes.c_int
    mod = import_python(_export("cart_pole", Lang.PYTHON), tmp_path, "cp_py")
    D = ctypes.c_double
    p = [0.1, -0.2]
    for q in ([0.3, 0.4], [ACOS45 - 1e-3, 0.0]):
        out = (D * 1)(123.0)
        assert fn((D * 2)(*q), (D * 2)(*p), out) == 0
        assert out[0] == pytest.approx(float(mod.u(q, p)[0]), rel=1e-12)
    for q in ([ACOS45 + 1e-3, 0.0], [-1.0, 0.0], [float("nan"), 0.0]):
        out = (D * 1)(123.0)
        assert fn((D * 2)(*q), (D * 2)(*p), out) == 1  # CART_POLE_OUTSIDE_DOMAIN
        assert out[0] == 123.0  # u is left alone: no nan, no inf
    assert "#define CART_POLE_OUTSIDE_DOMAIN 1" in code.header


def test_region_starts_outside_the_domain_diverge_by_domain() -> None:
    # Before the domain was plugged in, these cart-pole starts (|q1| = 0.9 > acos(4/5)) were
    # classified "non-finite" (the law is nan there); the box decides now.
    s = load_system(SYSTEMS / "cart_pole.yaml")
    field = compile_field(s, default_gains(s, {}))
    X0 = np.array([[0.9, 0.0, 0.0, 0.0], [-0.9, 0.0, 0.0, 0.0]])
    res = integrate_starts(field, X0, 1.0, domain=_domain("cart_pole"))
    assert [Outcome(list(Outcome)[o]) for o in res.outcome] == [Outcome.DIVERGED] * 2
    assert [list(Divergence)[k] for k in res.divergence] == [Divergence.DOMAIN] * 2
