"""Verdict branches and warnings of `idapbc check`, each on a design constructed by hand.

* marginal linearization with eta not exact: inconclusive, exit 3 (marginal_not_exact.yaml);
* the warnings alpha-diagonal-zero, kinetic-pde and lmi-margin;
* a decided fail in symbolic mode (free parameters, yet no gain for any of their values);
* `--scan` finding an interval (scan_interval.yaml).
The derivations are in the fixtures' header comments and in the docstrings below.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from idapbc_cli.cli import app

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
DATA = Path(__file__).resolve().parent / "data"
runner = CliRunner()


def check(path: Path, *args: str) -> tuple[int, list[str]]:
    result = runner.invoke(app, ["check", str(path), *args])
    return result.exit_code, result.stdout.splitlines()


def check_json(path: Path, *args: str) -> tuple[int, dict]:
    result = runner.invoke(app, ["check", str(path), "--json", *args])
    return result.exit_code, json.loads(result.stdout)


def codes(doc: dict) -> list[str]:
    return [w["code"] for w in doc["warnings"]]


# ----------------------------------------------------------------------------- marginal


def test_marginal_with_eta_not_exact_is_inconclusive() -> None:
    # By hand (fixture header): beta = [[4, 1], [1, 0]], alpha = e2 e2^T, rho = 4,
    # det(k alpha + beta) = 4k - 1, so k > 1/4 and the probe is k = 1/2. A_cl is block
    # triangular: s^2 + 4 (q1, undamped: +-2i) and s^2 + s + 1/2 (q2: -1/2 +- i/2).
    code, lines = check(DATA / "marginal_not_exact.yaml")
    assert code == 3
    assert "  case A2, A3   rho = 4" in lines
    assert "  admissible: k > 0.25  (= 1/4)   [formula (15), cross-checked by the exact bound]" in lines
    assert "  at k = 0.5, Kv = [[1.0]]: marginal  (max Re = 0)" in lines
    assert "  eigenvalues: 0 + 2i, 0 - 2i, -0.5 + 0.5i, -0.5 - 0.5i" in lines
    assert any(line.startswith("verdict: INCONCLUSIVE condition (8) holds for k > 0.25, but the") for line in lines)
    code, doc = check_json(DATA / "marginal_not_exact.yaml")
    assert code == 3 and doc["verdict"] == "inconclusive" and doc["exit_code"] == 3
    assert doc["linearization"]["verdict"] == "marginal"
    assert doc["eta_skew_norm"] == pytest.approx(2**0.5, rel=1e-15)  # S = [[0, 1], [-1, 0]]
    assert doc["reason"] == (
        "condition (8) holds for k > 0.25, but the linearization at the probe k = 0.5 is marginal"
        " and eta is not exact, so neither Theorem 1 nor the linearization decides"
    )
    assert codes(doc) == ["eta-not-exact", "alpha-diagonal-zero"]


def test_marginal_with_eta_exact_still_passes(tmp_path: Path) -> None:
    # The same fixture without the coupling (V = 2 q1^2): J = diag(4, 0) is symmetric, so
    # Theorem 1's Lyapunov function H_d + eta exists; beta = diag(4, 0) gives k > 0 (probe 1)
    # and A_cl decouples into s^2 + 4 (undamped) and s^2 + s + 1: marginal, and a pass.
    text = (DATA / "marginal_not_exact.yaml").read_text()
    path = tmp_path / "marginal_exact.yaml"
    path.write_text(text.replace('V: "2*q1**2 + 2*q1*q2"', 'V: "2*q1**2"'))
    code, doc = check_json(path)
    assert doc["eta_skew_norm"] == 0 and "eta-not-exact" not in codes(doc)
    assert doc["linearization"]["gains"] == {"k": 1.0}
    assert doc["linearization"]["verdict"] == "marginal"
    assert code == 0 and doc["verdict"] == "pass"


# ----------------------------------------------------------------------------- warnings


def test_alpha_diagonal_zero_warning_is_raised_only_when_an_entry_is_zero() -> None:
    # alpha = diag(0, 1): alpha_1 = 0, the paper's -beta1/alpha1 is undefined and dropped;
    # the matching beta1 = 4 > 0, so a gain exists (k > 1/4, from the other terms).
    code, lines = check(DATA / "marginal_not_exact.yaml")
    assert (
        "warning alpha-diagonal-zero: alpha_1 or alpha_3 is zero: the paper's (15) divides by it; that term"
        in lines
    )
    assert "    (15) term -beta3/alpha3 = 0" in lines
    assert not any("-beta1/alpha1" in line for line in lines)
    # The Pendubot's alpha = [[1, 5/9], [5/9, 25/81]] has no zero on its diagonal.
    code, doc = check_json(SYSTEMS / "pendubot.yaml")
    assert "alpha-diagonal-zero" not in codes(doc)


def test_kinetic_pde_warning_without_the_pendubots_J2(tmp_path: Path) -> None:
    # systems/pendubot.yaml says (4) has no solution with J2 = 0 (it would need
    # d(M^-1)_11/dq2 = 0, but (M^-1)_11 = c2/(c1 c2 - c3^2 cos^2 q2) varies). Dropping J2 must
    # raise kinetic-pde; the linearization does not involve J2, so the verdict stays fail.
    text = (SYSTEMS / "pendubot.yaml").read_text()
    start, end = text.index("# J2 = [[0, j]"), text.index("# Paper's figures")
    path = tmp_path / "pendubot_no_j2.yaml"
    path.write_text(text[:start] + text[end:])
    code, doc = check_json(path)
    assert code == 1 and doc["verdict"] == "fail"
    assert codes(doc) == ["kinetic-pde", "eta-not-exact"]
    kin = [w for w in doc["warnings"] if w["code"] == "kinetic-pde"][0]
    assert kin["message"].startswith("(4) does not hold with J2 = 0: relative residual ")
    assert [c["status"] for c in doc["checks"] if c["id"] == "kinetic_pde"] == ["warn"]
    # With the file's J2 there is no such warning.
    _, doc = check_json(SYSTEMS / "pendubot.yaml")
    assert "kinetic-pde" not in codes(doc)


def test_lmi_margin_warning_and_the_given_gains_decide() -> None:
    # Cable robot with g = 1e-8: beta = diag(0, 0, m g / |y_d|) = diag(0, 0, 1e-8). The LMI
    # asks C(k) >= eps I with eps = 1e-6 max(1, |beta|) = 1e-6, impossible since
    # C(k)_33 = 1e-8 for every k; but Finsler says beta > 0 on null(alpha_1) n null(alpha_2)
    # = span(e3), so gains exist, and the file's k1 = k2 = 10 give C = diag(10, 40, 1e-8) > 0.
    # The linearization at those gains is marginal (the z swing, omega = 1e-4, is undamped)
    # and eta is exact: the verdict is pass, as without the tiny g.
    code, doc = check_json(SYSTEMS / "cable_robot.yaml", "--set", "g=1/100000000")
    assert "lmi-margin" in codes(doc)
    assert doc["lmi"]["outcome"] == "infeasible" and doc["finsler"]["feasible"] is True
    assert doc["given_ok"] is True and doc["given_min_eig"] == pytest.approx(1e-8, rel=1e-9)
    assert doc["linearization"]["verdict"] == "marginal"
    assert code == 0 and doc["verdict"] == "pass"


def test_lmi_margin_without_given_gains_is_not_a_fail() -> None:
    # The same design without gains: Finsler proves gains exist, the LMI finds none with
    # its margin. "No gain can satisfy (8)" would be false; nothing verified remains, so
    # the answer is inconclusive (exit 3).
    code, doc = check_json(DATA / "cable_robot_nogains.yaml", "--set", "g=1/100000000")
    assert "lmi-margin" in codes(doc)
    assert doc["finsler"]["feasible"] is True
    assert code == 3 and doc["verdict"] == "inconclusive"
    assert "no gain can satisfy" not in doc["reason"]


def _sweep_rows(*args: str) -> tuple[int, list[dict[str, str]]]:
    """Exit code and CSV rows of ``idapbc sweep`` (comment lines starting with '#' skipped)."""
    result = runner.invoke(app, ["sweep", *args])
    lines = [ln for ln in result.stdout.splitlines() if ln and not ln.startswith("#")]
    head = lines[0].split(",")
    return result.exit_code, [dict(zip(head, ln.split(","), strict=True)) for ln in lines[1:]]


def test_sweep_agrees_with_check_when_only_the_lmi_margin_fails() -> None:
    # The point of test_lmi_margin_warning_and_the_given_gains_decide as a sweep: check says
    # pass (Finsler feasible, given gains satisfy (8), marginal with eta exact).
    code, rows = _sweep_rows(str(SYSTEMS / "cable_robot.yaml"), "--grid", "g=0.00000001:0.00000001:1", "--linearize")
    assert code == 0
    (row,) = rows
    assert row["gains_ok"] == "true" and row["min_eig"] == "1e-08"
    assert row["feasible"] == "true" and row["verdict"] == "pass"
    assert row["lmi"] == "infeasible" and row["warnings"] == "lmi-margin"


def test_sweep_lmi_margin_without_given_gains_is_inconclusive_as_in_check() -> None:
    # test_lmi_margin_without_given_gains_is_not_a_fail as a sweep: Finsler proves gains
    # exist, the LMI misses its margin, no gains settle it: inconclusive, not infeasible.
    code, rows = _sweep_rows(
        str(DATA / "cable_robot_nogains.yaml"), "--grid", "g=0.00000001:0.00000001:1", "--linearize"
    )
    assert code == 0
    (row,) = rows
    assert row["feasible"] == "" and row["lmi"] == "infeasible"
    assert (row["verdict"], row["reason"]) == ("inconclusive", "lmi-inconclusive")
    assert row["warnings"] == "lmi-margin"


# ----------------------------------------------------------------------------- symbolic


def test_symbolic_mode_decided_fail_by_finsler() -> None:
    # symbolic_fail.yaml with w free: alpha = diag(0, w^2), null space e1 for every w != 0,
    # and e1^T beta e1 = -4: no gain for any w.
    code, doc = check_json(DATA / "symbolic_fail.yaml", "--set", "w=null")
    assert doc["alpha"]["k"] == [[0.0, 0.0], [0.0, "w**2"]]
    assert doc["finsler"]["feasible"] is False and doc["feasible"] is False
    assert code == 1 and doc["verdict"] == "fail"
    assert doc["reason"] == "no gain can satisfy (8) for these parameters: change M_d"
    # And numerically (w = 2 in the file) the same conclusion.
    code, doc = check_json(DATA / "symbolic_fail.yaml")
    assert code == 1 and doc["feasible"] is False


def test_symbolic_mode_decided_fail_by_rho() -> None:
    # Inertia wheel with a1 = 3 (a1 + a2 = 1 > 0) and I2 free. docs/method.md: for n = 2 and one
    # gain, w^T beta w = rho with w = (a2, -a1) spanning null(alpha), and a gain exists iff
    # rho > 0. By hand: gam1 = -I1 (a2 + a3)/(I2 (a1 + a2)) = -3/I2, so
    # alpha = [[9/I2^2, -3/I2], [-3/I2, 1]]; Jg = (-m3, 0) = (-10, 0), D = [[-5, 0], [-5, 0]],
    # M_d^-1 = [[5, 2], [2, 3]]/11, J = diag(1, I2) M_d^-1 D = [[-35/11, 0], [-25 I2/11, 0]],
    # beta = [[-35/11, -25 I2/22], [-25 I2/22, 0]]; rho = -35/11 - 2 (3/I2)(25 I2/22) = -10
    # for every I2 != 0. No gain exists whatever I2 is: a decided fail.
    code, doc = check_json(SYSTEMS / "inertia_wheel.yaml", "--set", "I2=null", "--set", "a1=3")
    assert doc["rho"] == -10
    assert code == 1 and doc["verdict"] == "fail"


# ----------------------------------------------------------------------------- scan


def test_scan_finds_the_hurwitz_interval() -> None:
    # scan_interval.yaml: the Hurwitz determinants of A_cl are 8/7, 2(14k + 3)/7, 108/49 and
    # (108/49)(63k/8), all positive for every k > 0, so the whole scanned range is one
    # interval, touching both ends; it includes gains below the (8) bound 2/49.
    code, lines = check(DATA / "scan_interval.yaml", "--scan", "--scan-range", "1e-3:1e3")
    assert code == 0
    assert "  scan: hurwitz for k in [0.001, 1000] (reaches the scan boundary at 0.001, 1000)" in lines
    code, doc = check_json(DATA / "scan_interval.yaml", "--scan", "--scan-range", "1e-3:1e3")
    scan = doc["scan"]
    assert scan["gain"] == "k" and scan["k_range"] == [0.001, 1000.0]
    assert scan["unconfirmed"] == []
    assert [(iv["lo"], iv["hi"], iv["lo_at_bound"], iv["hi_at_bound"]) for iv in scan["intervals"]] == [
        (0.001, 1000.0, True, True)
    ]
    assert doc["bounds"]["k"]["exact"] == "2/49"


def test_symbolic_mode_messages_have_no_nan_and_no_empty_lists() -> None:
    # In symbolic mode |S| has no numeric value and Finsler no numeric eigenvalues; the
    # messages said "|S| = nan" and "(eigenvalues )".
    code, doc = check_json(DATA / "symbolic_fail.yaml", "--set", "w=null")
    eta = [w["message"] for w in doc["warnings"] if w["code"] == "eta-not-exact"]
    assert eta == [
        "the Jacobian J of grad eta is not symmetric at q_d (S is not identically zero): eta is not"
        " a function, so Theorem 1's proof does not apply and condition (8) is not sufficient;"
        " the linearization decides"
    ]
    code, lines = check(DATA / "symbolic_fail.yaml", "--set", "w=null")
    text = " ".join(" ".join(lines).split())
    assert "nan" not in text and "(eigenvalues )" not in text
    assert "Finsler: beta is not positive definite on the 1-dimensional common null space of the alpha_i, where no gain acts" in text


# ----------------------------------------------------------------------------- exact A_cl


def test_an_exactly_marginal_rational_design_is_not_hurwitz() -> None:
    # marginal_rounding.yaml (derivation in its header): A_cl has the characteristic
    # polynomial (s^2 + s + 3)(s^2 + 1/3) at k = 3, exactly marginal, and eta is not exact.
    # Its float rounding has max Re = -3.9e-17, which the 50-digit decision on the float
    # matrix called hurwitz (a wrong pass); the exact decision says marginal.
    code, doc = check_json(DATA / "marginal_rounding.yaml")
    assert doc["linearization"]["verdict"] == "marginal"
    assert code == 3 and doc["verdict"] == "inconclusive"
    assert doc["reason"].endswith("is marginal and eta is not exact, so neither Theorem 1 nor the linearization decides")
    # The eigenvalues of the exact matrix: -1/2 +- i sqrt(11)/2 and +-i/sqrt(3).
    ev = sorted(doc["linearization"]["eigenvalues"], key=lambda z: (-z[0], -z[1]))
    assert sorted(round(z[1], 12) for z in ev[:2]) == [-round(3 ** -0.5, 12), round(3 ** -0.5, 12)]
    assert all(abs(z[0]) < 1e-40 for z in ev[:2])
    assert ev[2][0] == pytest.approx(-0.5, rel=1e-14)


def test_the_independent_oracle_agrees_that_the_rounding_design_is_marginal() -> None:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from oracle import build

    o = build(DATA / "marginal_rounding.yaml")
    lin = o.linearize()
    assert lin.verdict == "marginal" and not lin.hurwitz_exact
    assert o.verdict() == "inconclusive"


def test_exact_stability_decides_the_axis_exactly() -> None:
    import sympy as sp

    from idapbc_cli.analysis.closed_loop import Stability, exact_stability

    def companion(coeffs: list[int]) -> sp.Matrix:  # monic s^N + c1 s^(N-1) + ... + cN
        N = len(coeffs)
        A = sp.zeros(N, N)
        for i in range(N - 1):
            A[i, i + 1] = 1
        for j, c in enumerate(reversed(coeffs)):
            A[N - 1, j] = -c
        return A

    # (s + 1)(s^2 + s + 1) = s^3 + 2 s^2 + 2 s + 1: hurwitz
    assert exact_stability(companion([2, 2, 1])) is Stability.HURWITZ
    # (s + 1)(s^2 + 4) = s^3 + s^2 + 4 s + 4: marginal
    assert exact_stability(companion([1, 4, 4])) is Stability.MARGINAL
    # s^4 + 4 = (s^2 - 2 s + 2)(s^2 + 2 s + 2): roots +-1 +-i, mirrored across the axis
    assert exact_stability(companion([0, 0, 0, 4])) is Stability.UNSTABLE
    # (s^2 + 1)(s - 1) = s^3 - s^2 + s - 1: on the axis and in the right half-plane
    assert exact_stability(companion([-1, 1, -1])) is Stability.UNSTABLE
    # (s^2 + 1)^2: a double pair on the axis, nothing in the right half-plane
    assert exact_stability(companion([0, 2, 0, 1])) is Stability.MARGINAL


def test_marginal_with_eta_exact_needs_the_kinetic_pde(tmp_path: Path) -> None:
    # marginal_not_exact.yaml without the coupling (V = 2 q1^2) has eta exact and a marginal
    # A_cl (s^2 + 4)(s^2 + s + 1) at the probe k = 1. With M = diag(1, 1 + q1^2), M_d = I and
    # no J2, (4) does not hold (M^-1 varies, M_d is constant), so Theorem 1's H_d + eta is not
    # shown to be a Lyapunov function: inconclusive, not pass. At q_d = 0, M = I, so A_cl,
    # (8) and the probe are unchanged.
    text = (DATA / "marginal_not_exact.yaml").read_text()
    text = text.replace('V: "2*q1**2 + 2*q1*q2"', 'V: "2*q1**2"')
    path = tmp_path / "marginal_kinetic.yaml"
    path.write_text(text.replace("M: [[1, 0], [0, 1]]", 'M: [[1, 0], [0, "1 + q1**2"]]', 1))
    code, doc = check_json(path)
    assert "kinetic-pde" in codes(doc) and "eta-not-exact" not in codes(doc)
    assert doc["linearization"]["verdict"] == "marginal"
    assert code == 3 and doc["verdict"] == "inconclusive"
    assert "the kinetic PDE (4) is not shown to hold" in doc["reason"]
