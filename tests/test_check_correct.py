"""``idapbc check --correct``: the corrected law judged like any other design (issue 11).

The figures are derived here by hand, independently of idapbc_cli.analysis.correction: for the
Pendubot (systems/pendubot.yaml, the paper's numbers with g = 10) the one symmetry
condition of J_C = M M_d^-1 (D + G C) is linear in C = [c1, c2], its minimum-norm
solution is C = [1300/53, -2340/53], beta_C = J_C, and the bound of (8) with beta_C is
(b2^2 - b1 b3)/rho.  The corrected linearization is built from the same matrices with numpy.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
DATA = ROOT / "tests" / "data"
runner = CliRunner()
R = sp.Rational


def _json(*args: str) -> tuple[int, dict]:
    res = runner.invoke(app, ["check", *args, "--json"])
    return res.exit_code, json.loads(res.stdout)


def _pendubot_by_hand() -> dict[str, object]:
    # At q_d = 0: M = [[c1 + c2 + 2 c3, c2 + c3], [c2 + c3, c2]], M_d^-1 = [[a1, b1], [b1, X0]],
    # G = [1, 0]^T, G_perp = [0, 1], G_perp grad V = -c5 g sin(q1 + q2): Jg = [-c5 g, -c5 g].
    M = sp.Matrix([[8, R(5, 2)], [R(5, 2), 1]])
    Mdi = sp.Matrix([[1, -5], [-5, 27]])
    G = sp.Matrix([1, 0])
    D = sp.Matrix([[0, 0], [-20, -20]])
    c1, c2 = sp.symbols("c1 c2")
    JC = M * Mdi * (D + G * sp.Matrix([[c1, c2]]))
    e = sp.expand(JC[0, 1] - JC[1, 0])  # a c1 + b c2 + r0 = 0
    a, b = e.coeff(c1), e.coeff(c2)
    r0 = e - a * c1 - b * c2
    C = sp.Matrix([[a, b]]) * (-r0) / (a**2 + b**2)
    beta = JC.subs({c1: C[0], c2: C[1]})
    alpha = sp.Matrix([[1, R(5, 9)], [R(5, 9), R(25, 81)]])
    rho = alpha[0, 0] * beta[1, 1] + alpha[1, 1] * beta[0, 0] - 2 * alpha[0, 1] * beta[0, 1]
    bound = (beta[0, 1] ** 2 - beta[0, 0] * beta[1, 1]) / rho
    k = 2 * bound
    f = lambda X: np.array(X.tolist(), dtype=float)  # noqa: E731
    Mf, Mdf = f(M), np.linalg.inv(f(Mdi))
    stiff = Mdf @ np.linalg.solve(Mf, float(k) * f(alpha)) + f(D) + f(G) @ f(C)
    A = np.block([[np.zeros((2, 2)), np.linalg.inv(Mf)], [-stiff, -f(G) @ f(G).T @ f(Mdi)]])
    return {"C": C, "beta": beta, "rho": rho, "bound": bound, "max_re": max(np.linalg.eigvals(A).real)}


def test_pendubot_corrected_figures_are_the_hand_derivation() -> None:
    hand = _pendubot_by_hand()
    assert hand["C"] == sp.Matrix([[R(1300, 53), R(-2340, 53)]])
    assert hand["bound"] == R(36855, 53) and hand["rho"] == R(560, 81)
    code, doc = _json(str(SYSTEMS / "pendubot.yaml"), "--correct")
    c = doc["correction"]
    assert code == 0 and doc["verdict"] == "pass" and doc["reason"] == c["reason"]
    assert c["exists"] is True and c["C_exact"] == [["1300/53", "-2340/53"]]
    assert np.array(c["beta"]) == pytest.approx(np.array(hand["beta"].tolist(), dtype=float), rel=1e-12)
    assert c["bounds"]["k"]["exact"] == "36855/53"
    lin = c["linearization"]
    assert lin["gains"]["k"] == pytest.approx(float(2 * R(36855, 53)), rel=1e-12)
    assert lin["verdict"] == "hurwitz"
    assert lin["max_real_part"] == pytest.approx(float(hand["max_re"]), rel=1e-9)
    assert lin["max_real_part"] == pytest.approx(-0.09794, abs=5e-6)
    # Finsler and rho are those of the paper's design: the correction moves only the bound.
    assert doc["rho"] == pytest.approx(float(R(560, 81)), rel=1e-12)


def test_without_correct_a_fail_from_eta_not_exact_gets_the_correction_line() -> None:
    res = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml")])
    assert res.exit_code == 1
    text = " ".join(res.stdout.split())
    assert (
        "correction: with u_C = u - C (q - q_d), (8) is sufficient: k > 695.38, linearization hurwitz"
        " (run with --correct)"
    ) in text
    # The JSON without --correct is the paper's design only (the key is additive and absent).
    code, doc = _json(str(SYSTEMS / "pendubot.yaml"))
    assert code == 1 and "correction" not in doc


@pytest.mark.parametrize("name", sorted(p.stem for p in SYSTEMS.glob("*.yaml")))
def test_every_bundled_design_passes_when_corrected(name: str) -> None:
    code, doc = _json(str(SYSTEMS / f"{name}.yaml"), "--correct")
    assert doc["finsler"]["feasible"] is True
    assert code == 0 and doc["verdict"] == "pass", doc["reason"]
    lin = doc["correction"]["linearization"]
    if name == "cable_robot":
        # J is already symmetric: C = 0, and the verdict is the paper's (marginal, eta exact).
        assert doc["correction"]["C_exact"] == [["0", "0", "0"], ["0", "0", "0"]]
        assert lin["verdict"] == "marginal"
        assert _json(str(SYSTEMS / f"{name}.yaml"))[1]["verdict"] == "pass"
    else:
        assert lin["verdict"] == "hurwitz" and lin["max_real_part"] < 0


def test_given_gains_below_the_corrected_bound_fail() -> None:
    # 600 < 36855/53 ≈ 695.38: (8) with beta_C does not hold.
    code, doc = _json(str(SYSTEMS / "pendubot.yaml"), "--correct", "--gain", "k=600")
    assert code == 1 and doc["verdict"] == "fail"
    assert doc["correction"]["linearization"] is None or doc["correction"]["verdict"] == "fail"


def test_no_correction_for_this_md_keeps_the_papers_verdict_and_gives_a_target() -> None:
    code, doc = _json(str(DATA / "coupled_4dof_no_correction.yaml"), "--correct")
    c = doc["correction"]
    assert c["exists"] is False and c["target_Md"] is not None
    # The hand optimum of the fixture: M_d(q_d) = [[4 I, I], [I, 2 I]].
    target = np.array(c["target_Md"])
    expect = np.block([[4 * np.eye(2), np.eye(2)], [np.eye(2), 2 * np.eye(2)]])
    assert np.max(np.abs(target - expect)) < 1e-3
    assert doc["verdict"] == _json(str(DATA / "coupled_4dof_no_correction.yaml"))[1]["verdict"]


def test_correct_with_free_parameters_is_a_usage_error() -> None:
    res = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), "--correct", "--set", "X0=null"])
    assert res.exit_code == 2
    assert "the exactness correction needs a value for every parameter (free: X0)" in res.stderr


def test_summary_table_of_corrected_checks_shows_the_corrected_figures() -> None:
    # With --correct the verdict is the corrected law's, so the row shows its bound
    # (36855/53 ≈ 695.38, derived above) and linearization, not the paper's 2444.46/unstable.
    res = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), str(SYSTEMS / "cable_robot.yaml"), "--correct"])
    assert res.exit_code == 0
    row = next(ln for ln in res.stdout.splitlines() if "│ pendubot" in ln)
    assert "k > 695.38" in row and "hurwitz (corrected)" in row and "2444.46" not in row


# ----------------------------------------------------------------------------- one rule (issue 18)
# check --correct runs check's own pipeline on the corrected law, as sweep --correct does.
# Each test below failed with the former separate rule (correction.corrected_verdict).


def _sweep_rows(path: Path, *args: str) -> list[dict[str, str]]:
    res = runner.invoke(app, ["sweep", str(path), *args, "--correct"])
    assert res.exit_code in (0, 1, 3), res.output
    lines = [ln for ln in res.stdout.splitlines() if not ln.startswith("#")]
    header = lines[0].split(",")
    return [dict(zip(header, ln.split(","), strict=True)) for ln in lines[1:]]


def test_correct_without_linearization_is_theorem_1_like_the_sweep() -> None:
    import idapbc_cli as ip

    s = ip.load(SYSTEMS / "cart_pole.yaml")
    r = ip.check(s, correct=True, linearize=False)
    # J_C is symmetric, so (8) with beta_C is sufficient: Theorem 1, nothing linearized.
    assert (r.verdict.value, r.reason_code) == ("pass", "theorem-1")
    assert r.correction is not None and r.correction.linearization is None
    k = 2 * r.correction.bounds_as_dict()["k"]["lower"]
    (row,) = _sweep_rows(SYSTEMS / "cart_pole.yaml", "--grid", f"k={k}:{k}:1")
    assert (row["verdict"], row["reason"]) == ("pass", "theorem-1")


def test_correct_theorem_only_judges_by_condition_8_alone() -> None:
    import idapbc_cli as ip

    r = ip.check(ip.load(SYSTEMS / "cart_pole.yaml"), correct=True, theorem_only=True)
    assert (r.verdict.value, r.reason_code) == ("pass", "theorem-only")
    assert r.correction is not None and r.correction.linearization is None
    assert "judged by condition (8) alone" in r.reason


def test_marginal_corrected_loop_needs_the_kinetic_pde() -> None:
    # tests/data/marginal_kinetic.yaml (hand derivation in the file): C = 0, eta exact, the
    # loop marginal (+-2i undamped), (4) not shown: inconclusive, with or without --correct.
    code, d = _json(str(DATA / "marginal_kinetic.yaml"))
    assert (code, d["verdict"]) == (3, "inconclusive")
    code, d = _json(str(DATA / "marginal_kinetic.yaml"), "--correct")
    assert (code, d["verdict"]) == (3, "inconclusive")
    assert d["correction"]["C"] == [[0.0, 0.0]]
    assert d["correction"]["linearization"]["verdict"] == "marginal"
    assert "(4) is not shown to hold" in d["reason"]
    (row,) = _sweep_rows(DATA / "marginal_kinetic.yaml", "--grid", "k=1:1:1", "--linearize")
    assert (row["verdict"], row["reason"]) == ("inconclusive", "marginal-kinetic")


def test_an_undecided_model_check_demotes_the_corrected_verdict(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
    from idapbc_cli.analysis.model_checks import Check, CheckStatus

    check_mod = importlib.import_module("idapbc_cli.analysis.check")  # idapbc_cli.analysis.check is also ip.check

    real = check_mod.run_checks

    def with_undecided(system: object) -> list[Check]:
        return [*real(system), Check("pde", CheckStatus.UNDECIDED, "mocked: not decided")]  # type: ignore[arg-type]

    monkeypatch.setattr(check_mod, "run_checks", with_undecided)
    res = check_system(load_system(SYSTEMS / "pendubot.yaml"), CheckOptions(correct=True))
    # The corrected loop is hurwitz (k > 36855/53), but an undecided model check never passes.
    assert (res.verdict.value, res.reason_code, res.exit_code) == ("inconclusive", "model-undecided", 3)
    assert res.correction is not None and res.correction.linearization is not None
    assert res.correction.linearization.verdict.value == "hurwitz"
    assert "'pde' is undecided" in res.reason


def test_no_correction_keeps_the_papers_verdict_in_check_and_sweep() -> None:
    # tests/data/coupled_4dof_no_correction.yaml: X = [[1, -3], [3, 1]] is not symmetric, so
    # no C exists; check --correct and sweep --correct both keep the paper's verdict and reason.
    from idapbc_cli.analysis.check import CheckOptions, check_system, load_system

    path = DATA / "coupled_4dof_no_correction.yaml"
    probe = check_system(load_system(path), CheckOptions()).linearization
    assert probe is not None
    gains = {g: repr(v) for g, v in probe.gains.items()}
    plain = check_system(load_system(path), CheckOptions(gains=gains))
    res = check_system(load_system(path), CheckOptions(gains=gains, correct=True))
    assert res.correction is not None and not res.correction.exists
    assert (res.verdict.value, res.reason_code) == (plain.verdict.value, plain.reason_code) == ("fail", "unstable")
    grids = [a for g, v in gains.items() for a in ("--grid", f"{g}={v}:{v}:1")]
    rows = _sweep_rows(path, *grids, "--linearize")
    assert [(r["verdict"], r["reason"], r["corrected"]) for r in rows] == [("fail", "unstable", "false")]


def test_correct_scan_scans_the_corrected_loop() -> None:
    import idapbc_cli as ip

    r = ip.check(ip.load(SYSTEMS / "pendubot.yaml"), correct=True, scan=True)
    assert r.correction is not None and r.correction.result is not None
    scan = r.correction.result.scan
    assert scan is not None and len(scan.intervals) == 1
    # J_C symmetric: the corrected loop is port-Hamiltonian, hurwitz exactly where (8) with
    # beta_C holds (k > 36855/53, hand figure above) and its energy is indefinite below.
    assert scan.intervals[0].lo == pytest.approx(36855 / 53, rel=1e-8)
    assert r.scan is not None and not r.scan.intervals  # the paper's law: never hurwitz there


def test_controller_correct_uses_check_corrects_result() -> None:
    # controller --correct decides --allow-fail by the corrected verdict at its gains: the
    # same result as check --correct at those gains, also where the former rule passed a
    # marginal loop without (4) (tests/data/marginal_kinetic.yaml: inconclusive).
    from idapbc_cli.analysis.check import CheckOptions, check_system, load_system
    from idapbc_cli.analysis.condition import condition_matrices
    from idapbc_cli.analysis.correction import correction_for
    from idapbc_cli.design.controller import law_verdict

    for path, gains in ((SYSTEMS / "pendubot.yaml", {"k": 1390.0}), (DATA / "marginal_kinetic.yaml", {"k": 1.0})):
        s = load_system(path)
        corr = correction_for(s, condition_matrices(s), force=True)
        assert corr is not None
        lv, _ = law_verdict(s, gains, corr)
        res = check_system(s, CheckOptions(gains={g: repr(v) for g, v in gains.items()}, correct=True))
        assert (lv.verdict, lv.corrected_reason) == (res.verdict, res.reason)
    assert lv.verdict.value == "inconclusive"
