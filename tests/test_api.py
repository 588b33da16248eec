"""The Python API (import idapbc_cli as ip) and the sympy.physics.mechanics example."""

from __future__ import annotations

import runpy
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import idapbc_cli as ip
from idapbc_cli.analysis.check import CheckOptions, check_system, run_check
from idapbc_cli.base.errors import IdapbcError

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"


def test_import_is_cheap() -> None:
    """``import idapbc_cli`` loads neither sympy nor numpy (the CLI pays for what it uses)."""
    code = "import sys, idapbc_cli; print('sympy' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_api_names_are_the_functions() -> None:
    import types

    import idapbc_cli.analysis.check as check_module
    import idapbc_cli.design.controller as controller_module
    import idapbc_cli.sweeps.run as sweep_module

    # The modules are modules (no class hack on the package), and importing them does
    # not shadow the API functions: no module of the package has an API function's name.
    for mod in (check_module, controller_module, sweep_module):
        assert isinstance(mod, types.ModuleType)
    assert callable(ip.check) and ip.check.__module__ == "idapbc_cli.api"
    assert callable(ip.sweep) and ip.sweep.__module__ == "idapbc_cli.api"
    assert ip.controller is controller_module.controller
    assert type(ip) is types.ModuleType
    assert ip.System.from_sympy is not None


def test_load_and_check_match_the_cli_route() -> None:
    r = ip.check(ip.load(SYSTEMS / "pendubot.yaml"))
    ref = run_check(SYSTEMS / "pendubot.yaml")
    assert (r.verdict, r.reason_code, r.case, r.rho) == (ref.verdict, ref.reason_code, ref.case, ref.rho)
    # rho = 560/81 for the paper's Pendubot (docs: formula (15) with alpha, beta as printed).
    assert r.rho == pytest.approx(560 / 81, rel=1e-12)
    assert str(r).startswith("pendubot")
    md = r._repr_markdown_()
    assert md.startswith("## pendubot") and "### Verdict" in md and r.reason in md


def test_load_set_and_gains() -> None:
    s = ip.load(SYSTEMS / "pendubot.yaml", set={"X0": 27})
    r = ip.check(s, gains={"k": 3000})
    assert r.given_gains == {"k": 3000.0} and r.given_ok is True
    with pytest.raises(IdapbcError, match=r"gains= k: gain k = -1: the gains k_i of V_dh \(7\) must be positive"):
        ip.check(s, gains={"k": -1})


def test_sweep_columns_are_numpy_arrays_and_agree_with_check() -> None:
    s = ip.load(SYSTEMS / "pendubot.yaml")
    cols = ip.sweep(s, {"k": [3000.0, 5000.0]}, linearize=True)
    assert cols["k"].tolist() == [3000.0, 5000.0]
    assert isinstance(cols["rho"], np.ndarray) and cols["rho"].dtype == float
    for i, k in enumerate((3000, 5000)):
        r = check_system(s, CheckOptions(gains={"k": str(k)}))
        assert cols["verdict"][i] == r.verdict.value and cols["reason"][i] == r.reason_code
        assert cols["max_re"][i] == pytest.approx(r.linearization.max_real_part, rel=1e-9)
    both = ip.sweep(s, ["X0=26:126:2", "k=3000:4000:3"])
    assert len(both["index"]) == 6 and both["X0"].tolist() == [26.0] * 3 + [126.0] * 3


def test_sweep_refuses_a_gain_that_is_not_positive() -> None:
    with pytest.raises(IdapbcError, match="must be positive"):
        ip.sweep(ip.load(SYSTEMS / "pendubot.yaml"), {"k": [-1.0, 1.0]})


# ---------------------------------------------------------------------------- from_sympy


def _toy(**kw: object) -> ip.System:
    q1, q2, g = sp.symbols("q1 q2 g")
    args: dict[str, object] = {
        "Md": sp.Matrix([[2, 1], [1, 3]]),
        "invariants": [(3 * q1 - q2, "k")],
        "params": {g: sp.Rational(981, 100)},
        "gains": {"k": 5},
        "name": "toy",
    }
    args.update(kw)
    return ip.System.from_sympy([q1, q2], sp.eye(2), g * sp.cos(q2), sp.Matrix([[1], [0]]), **args)  # type: ignore[arg-type]


def test_from_sympy_matches_the_same_design_read_from_yaml() -> None:
    r = ip.check(_toy())
    ref = run_check(ROOT / "tests" / "data" / "toy.yaml")
    assert (r.verdict, r.case, r.reason_code) == (ref.verdict, ref.case, ref.reason_code)
    assert r.rho == pytest.approx(ref.rho, rel=1e-12)
    assert {g: b.exact for g, b in r.bounds.items()} == {g: b.exact for g, b in ref.bounds.items()}


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"Md": None}, "exactly one of Md and Md_inv"),
        ({"invariants": [(sp.Symbol("w") * sp.Symbol("q1"), "k")]}, r"invariants\[1\]: unknown symbol\(s\) w"),
        ({"invariants": [(sp.Function("f")(sp.Symbol("q1")), "k")]}, "undefined function"),
        ({"invariants": [("3*q1 - q2", "k")]}, "expected a sympy expression or a number, got str"),
        ({"Md": [[1, 2], [3]]}, "rows of one length"),
        # A parameter named as a coordinate would replace it everywhere (its value frozen
        # into the exported law while the header says pass): refused by name.
        ({"params": {sp.Symbol("q1"): 3}}, r"params\[q1\]: q1 is a coordinate; a parameter needs another name"),
        ({"params": {sp.Symbol("p2"): 3}}, r"params\[p2\]: p2 is a momentum"),
        # What a system file could not say is refused as the package's error, not a
        # TypeError/ValueError from deep inside sympy or numpy.
        ({"invariants": [(3 * sp.Symbol("q1") + sp.I * sp.Symbol("q2"), "k")]}, r"invariants\[1\]: complex numbers"),
        ({"invariants": [(sp.floor(sp.Symbol("q1")), "k")]}, r"invariants\[1\]: floor is not allowed"),
        ({"invariants": [(sp.Integral(sp.Symbol("q1"), sp.Symbol("q1")), "k")]}, r"Integral is not allowed"),
        ({"gains": {"k": float("nan")}}, r"gains\[k\]: expected a finite number, got nan"),
        ({"gains": {"k": sp.nan}}, r"gains\[k\]: nan is not allowed"),
        ({"Md": sp.Matrix([[sp.Integer(10) ** 5000, 1], [1, 3]])}, r"Md: a number has more than 8192 bits"),
        ({"invariants": [(sp.Symbol("q1") ** 100, "k")]}, r"the exponent 100 is larger than 64"),
    ],
)
def test_from_sympy_validates_its_inputs(kw: dict[str, object], message: str) -> None:
    with pytest.raises(IdapbcError, match=message):
        _toy(**kw)


def test_from_sympy_refuses_what_a_file_cannot_say_in_V() -> None:
    """V with I, floor(), an Integral or 10**5000: the package's error naming V (exit 2
    at the CLI), where a TypeError or ValueError escaped before."""
    q1, q2, g = sp.symbols("q1 q2 g")
    for extra, message in [
        (sp.I * q1**2, "V: complex numbers are not allowed"),
        (sp.floor(q1), "V: floor is not allowed"),
        (sp.Integral(q1, q1), "V: Integral is not allowed"),
        (sp.Integer(10) ** 5000 * q1**2, "V: a number has more than 8192 bits"),
        (sp.Float("1e5000") * q1**2, "V: a float is out of range"),
    ]:
        with pytest.raises(IdapbcError, match=message):
            ip.System.from_sympy(
                [q1, q2], sp.eye(2), g * sp.cos(q2) + extra, sp.Matrix([[1], [0]]), Md=sp.Matrix([[2, 1], [1, 3]]),
                invariants=[(3 * q1 - q2, "k")], params={g: sp.Rational(981, 100)})


def test_check_refuses_gain_values_that_are_not_finite_reals() -> None:
    s = _toy()
    for value, message in [
        (float("nan"), "expected a finite number, got nan"),
        (sp.I, "gains= k: complex numbers are not allowed"),
        (sp.nan, "gains= k: nan is not allowed"),
        (sp.Integer(10) ** 5000, "gains= k: a number has more than 8192 bits"),
    ]:
        with pytest.raises(IdapbcError, match=message):
            ip.check(s, gains={"k": value})


def test_from_sympy_never_parses_text() -> None:
    """Text is refused, not sympified: a string in V is an error, not an expression."""
    q1, q2 = sp.symbols("q1 q2")
    with pytest.raises(IdapbcError, match="got str"):
        ip.System.from_sympy([q1, q2], sp.eye(2), "__import__('os')", sp.Matrix([[1], [0]]), Md=sp.eye(2),
                             invariants=[(q1, "k")])


# ---------------------------------------------------------------------------- the example


def test_acrobot_mechanics_example_agrees_with_the_yaml_file() -> None:
    ns = runpy.run_path(str(ROOT / "examples" / "acrobot_mechanics.py"), run_name="example")
    r = ns["result"]
    ref = run_check(SYSTEMS / "acrobot.yaml")
    assert r.case == ref.case == "A1"
    assert r.rho == pytest.approx(ref.rho, rel=1e-12)
    # The bound is exact on both routes (rational input): the same rational.
    assert r.bounds["k"].exact is not None and Fraction(r.bounds["k"].exact) == Fraction(ref.bounds["k"].exact)
    assert r.bounds["k"].lower == pytest.approx(ref.bounds["k"].lower, rel=1e-12)
    assert r.verdict == ref.verdict and r.reason_code == ref.reason_code


def test_sweep_of_a_system_built_from_sympy() -> None:
    s = _toy(gains=None)
    cols = ip.sweep(s, {"k": [5.0, 50.0]}, linearize=True)
    for i, k in enumerate((5, 50)):
        r = ip.check(s, gains={"k": k})
        assert (cols["verdict"][i], cols["reason"][i]) == (r.verdict.value, r.reason_code)
    with pytest.raises(IdapbcError, match="can only be swept on a system read from a file"):
        q1, q2, g = sp.symbols("q1 q2 g")
        ip.sweep(_toy(gains=None, params={g: sp.Rational(981, 100)}), {"g": [1.0]})


def test_api_check_correct_and_controller() -> None:
    # The corrected Pendubot through the API: C = [1300/53, -2340/53] (derived by hand in
    # tests/test_check_correct.py) and pass; the exported corrected law says so in its header.
    s = ip.load(SYSTEMS / "pendubot.yaml")
    r = ip.check(s, correct=True)
    assert r.verdict.value == "pass" and r.correction is not None
    assert r.correction.correction.C_text() == [["1300/53", "-2340/53"]]
    assert r.paper is not None and r.paper.verdict.value == "fail"
    code = ip.controller(s, lang="python", correct=True)
    assert "# corrected: yes" in code.source and code.exportable


def test_api_sweep_correct_brackets_the_corrected_bound() -> None:
    # 36855/53 ≈ 695.38 is the corrected bound of the Pendubot (tests/test_check_correct.py):
    # k = 600 violates (8) with beta_C, k = 700 and twice the bound pass (hurwitz).
    cols = ip.sweep(SYSTEMS / "pendubot.yaml", {"k": [600.0, 700.0, 2 * 36855 / 53]}, linearize=True, correct=True)
    assert list(cols["verdict"]) == ["fail", "pass", "pass"]
    assert list(cols["reason"]) == ["gains-violate", "hurwitz", "hurwitz"]
    assert np.allclose(cols["C_1_1"], 1300 / 53) and np.allclose(cols["C_1_2"], -2340 / 53)


def test_jupyter_markdown_of_a_corrected_check_has_the_correction() -> None:
    r = ip.check(ip.load(SYSTEMS / "pendubot.yaml"), correct=True)
    md = r._repr_markdown_()
    assert "### Exactness correction" in md and "36855/53" in md
    assert md.index("### Exactness correction") < md.index("### Verdict")
