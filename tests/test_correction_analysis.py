"""Tests of idapbc_cli.analysis.check.analyse, its renderers, its JSON and its report section.

Expected figures are derived here without the package (docs/method.md, "The
exactness correction"): the Pendubot of systems/pendubot.yaml (g = 10) at
q_d = 0 written out by hand, the one symmetry equation of J_C solved for its
minimum-norm solution, the bound of the rank-one pencil k alpha + beta_C from
its determinant, and the corrected closed loop built with numpy from M, M_d,
G, D and C.  The n = 4 fixture's target M_d is the one derived in the comments
of tests/data/coupled_4dof_no_correction.yaml.
"""

from __future__ import annotations

import copy
import glob
import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from conftest import VALIDATORS, validate_document
from typer.testing import CliRunner

from idapbc_cli.analysis.check import CheckOptions, analyse, check_system, load_system
from idapbc_cli.analysis.classify import finsler
from idapbc_cli.analysis.condition import condition_matrices
from idapbc_cli.analysis.correction import CorrectionAnalysis
from idapbc_cli.cli import app
from idapbc_cli.output.render_correction import correction_markdown_lines, correction_text_lines

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = sorted(glob.glob(str(ROOT / "systems" / "*.yaml")))
FIXTURE_4DOF = ROOT / "tests" / "data" / "coupled_4dof_no_correction.yaml"
PENDUBOT = ROOT / "systems" / "pendubot.yaml"
R = sp.Rational


def f(Mx: sp.Matrix) -> np.ndarray:
    return np.array(sp.Matrix(Mx).evalf(30).tolist(), dtype=float)


def analysed(path: str | Path, **kw: object) -> CorrectionAnalysis:
    system = load_system(path)
    a = analyse(system, condition_matrices(system), force=True, **kw)  # type: ignore[arg-type]
    assert a is not None
    return a


# ----------------------------------------------------------------------------- the Pendubot, by hand


def pendubot_by_hand() -> dict[str, sp.Matrix | sp.Expr]:
    """systems/pendubot.yaml at q_d = 0 with g = 10 (c1 = 4, c2 = 1, c3 = 3/2, c5 = 2).

    M(0) = [[c1 + c2 + 2 c3, c2 + c3], [c2 + c3, c2]]; M_d^-1(0) = [[1, -5], [-5, 27]];
    G = e1, G_perp = [0, 1]; Jg = d(dV/dq2)/dq at 0 = [-c5 g, -c5 g], so
    D = G_perp^T Jg = [[0, 0], [-20, -20]].  alpha = [[1, 5/9], [5/9, 25/81]] (paper, IV.C).
    """
    M = sp.Matrix([[8, R(5, 2)], [R(5, 2), 1]])
    Mdinv = sp.Matrix([[1, -5], [-5, 27]])
    G = sp.Matrix([[1], [0]])
    D = sp.Matrix([[0, 0], [-20, -20]])
    alpha = sp.Matrix([[1, R(5, 9)], [R(5, 9), R(25, 81)]])
    c1, c2 = sp.symbols("c1 c2")
    JC = M * Mdinv * (D + G * sp.Matrix([[c1, c2]]))
    eq = sp.expand(JC[0, 1] - JC[1, 0])  # J_C symmetric: one linear equation a . c = b
    a = sp.Matrix([eq.diff(c1), eq.diff(c2)])
    b = -eq.subs({c1: 0, c2: 0})
    c = a * b / (a.T * a)[0, 0]  # its minimum-norm solution
    C = sp.Matrix([[c[0], c[1]]])
    betaC = JC.subs({c1: c[0], c2: c[1]})
    k = sp.Symbol("k")
    (kstar,) = sp.solve(sp.det(k * alpha + betaC), k)  # alpha has rank one: det is linear in k
    return {"M": M, "Md": Mdinv.inv(), "G": G, "D": D, "alpha": alpha, "C": C, "betaC": betaC, "kstar": kstar}


def hand_max_re(hand: dict[str, sp.Matrix | sp.Expr], k: float, C: np.ndarray | None) -> float:
    """max Re of [[0, M^-1], [-(Md M^-1 k alpha + D + G C), -G Kv G^T Md^-1]] with Kv = 1, by numpy."""
    M, Md, G, D, alpha = (f(hand[x]) for x in ("M", "Md", "G", "D", "alpha"))  # type: ignore[arg-type]
    Minv, Mdinv = np.linalg.inv(M), np.linalg.inv(Md)
    K = Md @ Minv @ (k * alpha) + D + (0 if C is None else G @ C)
    A = np.block([[np.zeros((2, 2)), Minv], [-K, -G @ G.T @ Mdinv]])
    return float(np.max(np.linalg.eigvals(A).real))


def test_pendubot_hand_figures() -> None:
    hand = pendubot_by_hand()
    assert hand["C"] == sp.Matrix([[R(1300, 53), R(-2340, 53)]])
    assert hand["betaC"] == sp.Matrix([[R(-35000, 53), R(-18620, 53)], [R(-18620, 53), R(-9520, 53)]])
    assert hand["kstar"] == R(36855, 53)


def test_pendubot_through_analyse() -> None:
    hand = pendubot_by_hand()
    a = analysed(PENDUBOT)
    assert a.exists and a.correction.exact
    assert a.correction.C == hand["C"]
    assert a.correction.beta == hand["betaC"]
    assert a.result is not None and a.lower()["k"] == hand["kstar"]
    assert a.result.two_by_two is not None and a.result.two_by_two.rho == R(560, 81)
    # The probe is twice the bound; the corrected loop there is hurwitz, the paper's is not.
    k = 2 * 36855 / 53
    assert a.gains == pytest.approx({"k": k}, rel=1e-12) and a.gains_given is False
    mre = hand_max_re(hand, k, f(hand["C"]))  # type: ignore[arg-type]
    assert mre == pytest.approx(-0.09794, abs=5e-5)
    assert hand_max_re(hand, k, None) > 3.9  # uncorrected at the same k: max Re ~ +4.0
    assert a.linearization is not None
    assert a.linearization.verdict.value == "hurwitz"
    assert a.linearization.max_real_part == pytest.approx(mre, rel=1e-8)
    assert a.verdict == "pass" and a.target is None


def test_pendubot_at_given_gains_below_the_corrected_bound_fails() -> None:
    a = analysed(PENDUBOT, gains={"k": R(600)})
    hand = pendubot_by_hand()
    # By hand: det(600 alpha + beta_C) < 0, so (8) with beta_C fails at k = 600.
    assert sp.det(600 * hand["alpha"] + hand["betaC"]) < 0  # type: ignore[operator]
    assert a.gains == {"k": 600.0} and a.gains_given is True
    assert a.result is not None and a.result.given_ok is False and a.reason_code == "gains-violate"
    assert a.verdict == "fail" and "fails at the given gains" in a.reason


def test_pendubot_hint_line() -> None:
    a = analysed(PENDUBOT)
    assert a.hint() == "with u_C = u - C (q - q_d), (8) is sufficient: k > 695.38, linearization hurwitz"
    assert "--correct" not in str(a.hint())  # the caller adds the flag


def test_no_key_and_no_force_gives_none() -> None:
    system = load_system(PENDUBOT)
    assert system.correction_spec is None
    assert analyse(system, condition_matrices(system)) is None


# ----------------------------------------------------------------------------- every benchmark


@pytest.mark.parametrize("path", SYSTEMS, ids=lambda p: Path(p).stem)
def test_every_finsler_design_passes_when_corrected(path: str) -> None:
    system = load_system(path)
    cm = condition_matrices(system)
    if not finsler([cm.alpha[g] for g in cm.gains], cm.beta).feasible:
        pytest.skip("the design does not pass Finsler's test")
    a = analysed(path)
    assert a.exists and a.verdict == "pass"
    assert a.linearization is not None
    # Independent: J_C = M Md^-1 (D + G C) is symmetric (numpy).
    JC = f(cm.M) @ np.linalg.inv(f(cm.Md)) @ (f(cm.D) + f(cm.G) @ a.correction.C_float())
    assert np.allclose(JC, JC.T, rtol=0, atol=1e-9 * max(1.0, float(np.abs(JC).max())))
    verdict = a.linearization.verdict.value
    if Path(path).stem == "cable_robot":
        assert a.correction.C == sp.zeros(2, 3)
        assert verdict == "marginal"  # eta exact: pass, stable but not asymptotically
    else:
        assert verdict == "hurwitz"
    assert a.hint() is not None and a.hint().startswith("with u_C = u - C (q - q_d), (8) is sufficient: ")  # type: ignore[union-attr]


@pytest.mark.parametrize(
    "path", [ROOT / "systems" / "cable_robot.yaml", ROOT / "tests" / "data" / "coupled_stable.yaml"], ids=lambda p: p.stem
)
def test_symmetric_J_gives_C_zero_and_the_same_verdict(path: Path) -> None:
    system = load_system(path)
    cm = condition_matrices(system)
    assert all(e == 0 for e in cm.skew)  # the premise: J symmetric
    r = check_system(system, CheckOptions())
    assert r.linearization is not None
    a = analyse(system, cm, gains=r.linearization.gains, force=True)
    assert a is not None and a.exists
    assert a.correction.C == sp.zeros(*cm.G.shape[::-1])
    assert a.correction.beta == cm.beta
    assert a.verdict == r.verdict.value
    assert a.linearization is not None
    assert a.linearization.eigenvalues == pytest.approx(r.linearization.eigenvalues, abs=1e-12)


# ----------------------------------------------------------------------------- no C: the n = 4 fixture


def test_4dof_fixture_has_no_correction_and_a_verified_target() -> None:
    a = analysed(FIXTURE_4DOF)
    assert not a.exists and a.verdict is None and a.hint() is None
    assert a.result is None and a.gains is None and a.linearization is None
    d = a.as_dict()
    assert d["exists"] is False and set(d) == {"exists", "reason", "asymmetry", "target_Md"}
    # X = 3 B - 2 I = [[1, -3], [3, 1]]: |X - X^T|_F / 2 = sqrt(18) (fixture comments).
    assert d["asymmetry"] == pytest.approx(np.sqrt(18), rel=1e-12)
    Md = np.array(d["target_Md"])
    # Hand target: M_d = [[4 I, I], [I, 2 I]] at distance 2 (fixture comments); verify it with numpy.
    I2 = np.eye(2)
    assert Md == pytest.approx(np.block([[4 * I2, I2], [I2, 2 * I2]]), abs=1e-4)  # an interior-point answer
    Jg = np.array([[3, 0, -1, 0], [0, 3, 0, -1]], dtype=float)
    Gp = np.array([[0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    X = Jg @ Md @ Gp.T  # M = I
    assert np.allclose(X, X.T, atol=1e-9)
    assert np.linalg.eigvalsh(Md)[0] > 0 and np.linalg.eigvalsh((X + X.T) / 2)[0] > 0
    text = "\n".join(correction_text_lines(a))
    assert "no C makes J_C symmetric" in text and "target M_d(q_d) = [4  0  1  0]" in text


# ----------------------------------------------------------------------------- JSON and its schema


def test_pendubot_as_dict() -> None:
    d = analysed(PENDUBOT).as_dict()
    assert set(d) == {"exists", "C", "C_exact", "beta", "skew_residual", "bounds", "linearization", "verdict", "reason"}
    assert d["C_exact"] == [["1300/53", "-2340/53"]]
    assert d["C"] == [[1300 / 53, -2340 / 53]]
    assert np.array(d["beta"]) == pytest.approx(np.array([[-35000, -18620], [-18620, -9520]]) / 53, rel=1e-15)
    assert d["skew_residual"] == 0.0
    assert d["bounds"] == {"k": {"lower": pytest.approx(36855 / 53, rel=1e-15), "upper": None, "strict": True, "exact": "36855/53"}}
    assert d["linearization"]["verdict"] == "hurwitz" and d["verdict"] == "pass"
    json.dumps(d)  # plain JSON


def _golden_check() -> dict[str, object]:
    doc: dict[str, object] = json.loads((ROOT / "tests" / "golden" / "check_pendubot.json").read_text())
    return doc


@pytest.mark.parametrize("path", [*SYSTEMS, str(FIXTURE_4DOF)], ids=lambda p: Path(p).stem)
def test_correction_object_is_valid_idapbc_check_1(path: str) -> None:
    doc = _golden_check()
    doc["correction"] = json.loads(json.dumps(analysed(path).as_dict()))
    assert validate_document(doc) == "idapbc.check/1"


@pytest.mark.parametrize(
    "mutate",
    [
        lambda c: c.pop("verdict"),
        lambda c: c.update(verdict="maybe"),
        lambda c: c.update(C_exact=[[1.5]]),
        lambda c: c["bounds"]["k"].pop("strict"),
        lambda c: c.update(exists=False),  # then reason/asymmetry/target_Md are required, and C is not allowed to stand in
    ],
)
def test_schema_rejects_a_broken_correction(mutate) -> None:  # type: ignore[no-untyped-def]
    doc = _golden_check()
    corr = json.loads(json.dumps(analysed(PENDUBOT).as_dict()))
    mutate(corr)
    doc["correction"] = corr
    assert list(VALIDATORS["idapbc.check/1"].iter_errors(copy.deepcopy(doc)))


# ----------------------------------------------------------------------------- renderers and the report


def test_text_lines_of_the_pendubot() -> None:
    lines = correction_text_lines(analysed(PENDUBOT))
    assert lines[0] == "Exactness correction: u_C = u - C (q - q_d)  (minimum-norm C)"
    assert "  C = [1300/53  -2340/53]" in lines
    assert "  beta_C = [-35000/53  -18620/53]" in lines and "           [-18620/53   -9520/53]" in lines
    assert "  case A1   rho = 560/81 ≈ 6.9136" in lines
    assert "  bound: k > 695.377  (= 36855/53)" in lines
    assert any(x.startswith("  linearization at k = 1390.75 (probe)") and "hurwitz (max Re = -0.09794)" in x for x in lines)
    assert lines[-1].startswith("  verdict (corrected): PASS  with u_C = u - C (q - q_d)")


def test_markdown_lines_of_the_pendubot() -> None:
    md = "\n".join(correction_markdown_lines(analysed(PENDUBOT)))
    assert md.startswith("### Exactness correction\n")
    assert r"C = \left[\begin{matrix}\frac{1300}{53} & - \frac{2340}{53}\end{matrix}\right]" in md
    assert "- bound: k > 695.377  (= 36855/53)" in md and "Corrected verdict: **PASS**" in md
    assert md.count("$$") % 2 == 0


def test_report_section_through_the_cli() -> None:
    r = CliRunner().invoke(app, ["report", str(PENDUBOT), "--no-plots"])
    assert r.exit_code == 1  # the paper's design fails; the report does not need check --correct
    text = r.stdout
    section = text.split("### Exactness correction: the paper's design and the corrected one")[1]
    assert "| C | [0, 0] | [1300/53, -2340/53] |" in section
    assert "| beta | [-550, -420; -420, -290] | [-35000/53, -18620/53; -18620/53, -9520/53] |" in section
    assert "| case (14) | A1 | A1 |" in section
    assert "| rho | 560/81 ≈ 6.91358 | 560/81 ≈ 6.91358 |" in section
    assert "| bound | k > 2444.46 (= 68445/28) | k > 36855/53 ≈ 695.377 |" in section
    assert "**unstable**" in section and "**hurwitz** (max Re = -0.09794) at k = 1390.75" in section
    assert "| verdict | **fail** | **pass** |" in section


def test_report_section_when_no_C_exists() -> None:
    r = CliRunner().invoke(app, ["report", str(FIXTURE_4DOF), "--no-plots"])
    section = r.stdout.split("### Exactness correction: the paper's design and the corrected one")[1]
    assert "No correction exists: no C makes J_C symmetric for this M_d" in section
    assert r"M_d(q_d)^{\mathrm{target}}" in section
