"""The exactness correction wired into files, simulate and controller (docs/method.md, "The exactness correction").

Second methods throughout:

* the corrected linearization ``closed_loop.linearize(..., C=...)`` against a
  central finite-difference Jacobian of simulate's corrected vector field;
* the corrected verdict against a nonlinear simulation from a small offset of q_d;
* the exported Python law (``controller --correct``) against simulate's law;
* the Pendubot's explicit C derived by hand: J_C symmetric is the one linear
  equation ``C1 = 9 C2/5 + 104`` (g = 10), so C = [104, 0] is valid; it is the
  minimum-norm C plus ``lambda G^T M_d^-1 M`` with ``lambda = -936/53``, which
  adds ``lambda (81/4) alpha`` to beta_C and moves the bound from 36855/53 to
  36855/53 + 936*81/(4*53) = 55809/53.  C = [100, 0] changes J_C by
  ``P dC`` with ``P = M M_d^-1 G = (-9/2, -5/2)`` and ``dC = (-4, 0)``: the skew
  part has the entries +-5, so ``|skew J_C|_F = 5 sqrt(2) = 7.071``.
"""

from __future__ import annotations

import importlib.util
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from test_controller import _system, invoke

import idapbc_cli as ip
from idapbc_cli.analysis.check import CheckOptions, check_corrected, load_system
from idapbc_cli.analysis.closed_loop import linearize
from idapbc_cli.analysis.condition import condition_matrices
from idapbc_cli.analysis.correction import (
    Correction,
    CorrectionAnalysis,
    CorrectionSource,
    corrected_linearization,
    correction_for,
)
from idapbc_cli.analysis.simulate import ClosedLoopField, compile_field, simulate
from idapbc_cli.base.errors import SpecError
from idapbc_cli.base.exact import to_numpy
from idapbc_cli.design.controller import controller, default_gains, file_correction
from idapbc_cli.model.system import System

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
FILES = sorted(SYSTEMS.glob("*.yaml"))
PENDUBOT = SYSTEMS / "pendubot.yaml"
OFFSET = 0.01


@cache
def _corrected(path: Path) -> tuple[Correction, dict[str, float]]:
    """The correction ``--correct`` applies and the gains it uses by default."""
    s = _system(path)
    corr = file_correction(s, force=True)
    assert corr is not None and corr.exists
    return corr, default_gains(s, {}, correction=corr)


def _field(path: Path, corrected: bool = True) -> ClosedLoopField:
    corr, gains = _corrected(path)
    return compile_field(_system(path), gains, correction=corr.C_float() if corrected else None)


def _with_key(tmp_path: Path, value: str) -> Path:
    """The Pendubot file with ``correction: VALUE`` appended (it is then the last line)."""
    out = tmp_path / "pendubot.yaml"
    out.write_text(PENDUBOT.read_text().rstrip("\n") + f"\ncorrection: {value}\n")
    return out


def _last_line(path: Path) -> int:
    return len(path.read_text().splitlines())


# ---------------------------------------------------------------------------
# The corrected linearization is the Jacobian of simulate's corrected field
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_corrected_linearization_is_the_jacobian_of_the_corrected_field(path: Path) -> None:
    s = _system(path)
    corr, gains = _corrected(path)
    cm = condition_matrices(s)
    n, m = s.n, s.m
    H = sum((gains[g] * to_numpy(cm.alpha[g]) for g in cm.gains), np.zeros((n, n)))
    A = linearize(
        to_numpy(cm.M), to_numpy(cm.Md), to_numpy(cm.G), to_numpy(cm.G_perp), to_numpy(cm.Jg), H, np.eye(m),
        C=corr.C_float(),
    )
    field = _field(path)
    x0 = np.concatenate([field.qd, np.zeros(n)])
    fd = np.zeros((2 * n, 2 * n))
    h = 1e-5
    for i in range(2 * n):
        e = np.zeros(2 * n)
        e[i] = h
        fd[:, i] = (field.rhs(0.0, x0 + e) - field.rhs(0.0, x0 - e)) / (2 * h)
    assert np.linalg.norm(fd - A) <= 1e-6 * np.linalg.norm(A)
    # The correction is not a no-op wherever J is not symmetric: the uncorrected field differs.
    if np.any(corr.C_float() != 0):
        plain = _field(path, corrected=False)
        dq = np.concatenate([np.full(n, h), np.zeros(n)])
        assert np.linalg.norm(plain.rhs(0.0, x0 + dq) - field.rhs(0.0, x0 + dq)) > 0


# ---------------------------------------------------------------------------
# The corrected benchmarks converge; the uncorrected Pendubot does not
# ---------------------------------------------------------------------------


def _run(path: Path, corrected: bool, horizon: float) -> tuple[str, float]:
    field = _field(path, corrected)
    n = field.n
    q0 = field.qd + OFFSET
    res, _, X, _ = simulate(field, q0, np.zeros(n), horizon, samples=101)
    final = np.concatenate([X[-1, :n] - field.qd, X[-1, n:]])
    return res.stop_reason, float(np.linalg.norm(final) / np.linalg.norm(q0 - field.qd))


@pytest.mark.parametrize("path", [p for p in FILES if p.stem != "cable_robot"], ids=lambda p: p.stem)
def test_corrected_benchmark_converges_from_a_small_offset(path: Path) -> None:
    s = _system(path)
    corr, gains = _corrected(path)
    lin = corrected_linearization(condition_matrices(s), corr, gains)
    assert lin.max_real_part < 0
    stop, ratio = _run(path, True, 8 / abs(lin.max_real_part))
    assert stop == "completed"
    assert ratio < 0.05


def test_cable_robot_is_exact_already_and_stays_bounded() -> None:
    # J is symmetric: C = 0, and the corrected loop is the uncorrected one (marginal:
    # the out-of-plane swing has no damping at q_d), so it stays near q_d without converging.
    corr, gains = _corrected(SYSTEMS / "cable_robot.yaml")
    assert corr.C == sp.zeros(2, 3) and gains == {"k1": 10.0, "k2": 10.0}
    stop, ratio = _run(SYSTEMS / "cable_robot.yaml", True, 20.0)
    assert stop == "completed" and 0.05 < ratio < 2


def test_uncorrected_pendubot_diverges_from_the_same_offset() -> None:
    corr, gains = _corrected(PENDUBOT)
    lin = corrected_linearization(condition_matrices(_system(PENDUBOT)), corr, gains)
    stop, ratio = _run(PENDUBOT, False, 8 / abs(lin.max_real_part))
    assert stop == "blew up" or ratio > 10


# ---------------------------------------------------------------------------
# The corrected verdict
# ---------------------------------------------------------------------------


def _verdict_at(s: System, corr: Correction, gains: dict[str, float]) -> CorrectionAnalysis:
    """The corrected law judged at ``gains`` by check's one pipeline."""
    cm = condition_matrices(s)
    return CorrectionAnalysis(corr, check_corrected(s, cm, corr, CheckOptions(gains=gains)), None)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_every_corrected_design_passes_at_its_default_gains(path: Path) -> None:
    s = _system(path)
    corr, gains = _corrected(path)
    v = _verdict_at(s, corr, gains)
    assert v.verdict == "pass" and v.result.given_ok is True
    expected = "marginal" if path.stem == "cable_robot" else "hurwitz"
    assert v.linearization is not None and v.linearization.verdict.value == expected


def test_pendubot_corrected_verdict_figures() -> None:
    s = _system(PENDUBOT)
    corr, gains = _corrected(PENDUBOT)
    assert corr.C == sp.Matrix([[sp.Rational(1300, 53), sp.Rational(-2340, 53)]])
    assert gains == {"k": pytest.approx(2 * 36855 / 53, rel=1e-15)}
    v = _verdict_at(s, corr, gains)
    assert v.reason == (
        "with u_C = u - C (q - q_d), condition (8) with beta_C holds for k > 695.377;"
        " the corrected linearization is hurwitz at the given gains (max Re = -0.0979), but zeta_min 0.03"
    )  # zeta_min = 0.030 (issue 19): the low-damping caveat
    # Below the corrected bound (8) fails, whatever the linearization says.
    low = _verdict_at(s, corr, {"k": 600.0})
    assert low.verdict == "fail" and low.result.given_ok is False
    assert low.reason == (
        "with u_C = u - C (q - q_d), condition (8) with beta_C fails at the given gains (it holds for k > 695.377)"
    )


# ---------------------------------------------------------------------------
# controller --correct equals simulate's corrected law
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_exported_corrected_python_equals_simulate_law(path: Path, tmp_path: Path) -> None:
    out = tmp_path / f"{path.stem}_corrected.py"
    r = invoke("controller", path, "--correct", "--lang", "python", "-o", out)
    assert r.exit_code == 0, r.output
    spec = importlib.util.spec_from_file_location(out.stem, out)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    corr, gains = _corrected(path)
    assert mod.CORRECTED is True and np.array_equal(mod.C, corr.C_float())
    field = _field(path)
    rng = np.random.default_rng(20261215)
    n = field.n
    for _ in range(200):
        q, p = field.qd + rng.uniform(-0.2, 0.2, n), rng.uniform(-0.2, 0.2, n)
        want = field.evaluate(np.concatenate([q, p]))[1]
        got = np.asarray(mod.u(q, p))
        # The same law by two routes of arithmetic (the export's solves, simulate's closed-form
        # inverses on stacks): they agree to rounding, a few ulps of the law's larger terms.
        assert np.max(np.abs(got - want)) <= 1e-11 * np.max(np.abs(want))


def test_controller_api_with_correct_matches_the_command() -> None:
    code = controller(_system(PENDUBOT), lang="python", correct=True)
    corr, gains = _corrected(PENDUBOT)
    assert code.corrected and code.gains == gains and code.exportable
    assert code.correction == ((1300 / 53, -2340 / 53),)
    plain = controller(_system(PENDUBOT), lang="python")
    assert not plain.corrected and not plain.exportable


def test_cli_controller_correct_header(tmp_path: Path) -> None:
    out = tmp_path / "law.py"
    r = invoke("controller", PENDUBOT, "--correct", "-o", out)
    assert r.exit_code == 0, r.output
    head = [line for line in out.read_text().splitlines() if line.startswith("#")][5:13]  # after the coding line
    assert head == [
        "# gains: k = 1390.754716981132",
        "# Kv: [[1.0]]",
        "# corrected: yes, u_C = u - C (q - q_d) with C = [[24.528301886792452, -44.15094339622642]]",
        "# check (uncorrected law) at these gains: fail: the given gains k = 1390.75 violate (8): min eig",
        "#     of sum k_i alpha_i + beta = -7.378 (admissible: k > 2444.46)",
        "# corrected law at these gains: pass: with u_C = u - C (q - q_d), condition (8) with beta_C holds",
        "#     for k > 695.377; the corrected linearization is hurwitz at the given gains (max Re =",
        "#     -0.0979), but zeta_min 0.03",  # zeta_min = 0.030 (issue 19)
    ]


def test_cli_controller_correct_refuses_a_failing_corrected_law(tmp_path: Path) -> None:
    out = tmp_path / "law.py"
    r = invoke("controller", PENDUBOT, "--correct", "--gain", "k=600", "-o", out)
    assert r.exit_code == 1
    assert r.stderr.splitlines() == [
        f"{PENDUBOT}: refusing to export the law at k = 600: its verdict is fail: with u_C = u - C (q - q_d),"
        " condition (8) with beta_C fails at the given gains (it holds for k > 695.377)",
        "give --allow-fail to export it anyway",
    ]
    assert not out.exists()
    r = invoke("controller", PENDUBOT, "--correct", "--gain", "k=600", "-o", out, "--allow-fail")
    assert r.exit_code == 0 and out.exists()


# ---------------------------------------------------------------------------
# simulate --correct
# ---------------------------------------------------------------------------


def test_cli_simulate_correct_says_corrected_and_prints_c() -> None:
    r = invoke("simulate", PENDUBOT, "--correct", "--t", "2", "--samples", "21")
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert lines[:2] == [
        "pendubot: simulated 2 s of 2 s at k = 1390.75 (LSODA, rtol 1e-08, atol 1e-10, 21 samples)",
        "  corrected: u_C = u - C (q - q_d) with C = [[1300/53, -2340/53]] = [[24.5283, -44.1509]] (minimum-norm)",
    ]
    plain = invoke("simulate", PENDUBOT, "--t", "2", "--samples", "21")
    assert not any("corrected" in line for line in plain.stdout.splitlines())


def test_cli_simulate_correct_json_carries_c() -> None:
    import json

    r = invoke("simulate", PENDUBOT, "--correct", "--t", "1", "--samples", "11", "--json")
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["correction"] == {"source": "min-norm", "C": [[1300 / 53, -2340 / 53]], "C_exact": [["1300/53", "-2340/53"]]}


# ---------------------------------------------------------------------------
# The correction: key
# ---------------------------------------------------------------------------


def test_key_min_norm_is_used_without_force(tmp_path: Path) -> None:
    s = load_system(_with_key(tmp_path, "min-norm"))
    assert s.correction_spec == "min-norm"
    corr = correction_for(s, condition_matrices(s))
    assert corr is not None and corr.source is CorrectionSource.MIN_NORM
    assert corr.C == sp.Matrix([[sp.Rational(1300, 53), sp.Rational(-2340, 53)]])
    # Without the key and without --correct there is no correction.
    assert correction_for(_system(PENDUBOT), condition_matrices(_system(PENDUBOT))) is None


def test_key_explicit_c_derived_by_hand(tmp_path: Path) -> None:
    # C = [104, 0] solves C1 = 9 C2/5 + 104; written with the parameter g = 10.
    s = load_system(_with_key(tmp_path, '[["104*g/10", 0]]'))
    cm = condition_matrices(s)
    corr = correction_for(s, cm)
    assert corr is not None and corr.exists and corr.source is CorrectionSource.GIVEN
    assert corr.C == sp.Matrix([[104, 0]])
    cond = check_corrected(s, cm, corr, CheckOptions())
    assert cond.bounds["k"].exact == str(sp.Rational(55809, 53))  # = 1053
    # --correct keeps the file's C (it does not replace it by the minimum-norm one).
    forced = correction_for(s, cm, force=True)
    assert forced is not None and forced.C == sp.Matrix([[104, 0]])
    r = invoke("validate", s.spec.path)
    assert r.exit_code == 0
    assert "✓  correction          the given C makes J_C = M M_d^-1 (D + G C) symmetric at q_d" in r.stdout.splitlines()


def test_key_invalid_c_is_a_located_error(tmp_path: Path) -> None:
    path = _with_key(tmp_path, "[[100, 0]]")
    line = _last_line(path)
    message = (
        f"{path}:{line}:13: correction: the given C leaves J_C = M M_d^-1 (D + G C) non-symmetric at q_d"
        " (|skew J_C| = 7.071); the minimum-norm C would make it symmetric"
    )
    s = load_system(path)
    with pytest.raises(SpecError) as exc:
        correction_for(s, condition_matrices(s))
    assert [p.format() for p in exc.value.problems] == [message]
    # check agrees with simulate and controller (README: a located exit 2), with and
    # without --correct, and through the API; validate reports the model check.
    for args in (("check",), ("check", "--correct"), ("check", "--json"), ("simulate",), ("controller",)):
        r = invoke(*args, path)
        assert (r.exit_code, r.stderr.splitlines()) == (2, [message]), args
    with pytest.raises(SpecError) as exc:
        ip.check(s)
    assert [p.format() for p in exc.value.problems] == [message]
    r = invoke("validate", path)
    assert r.exit_code == 1


def test_key_wrong_shape_is_a_located_error(tmp_path: Path) -> None:
    path = _with_key(tmp_path, "[[104, 0, 1]]")
    r = invoke("simulate", path, "--correct")
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [
        f"{path}:{_last_line(path)}:13: correction: C must be 1 x 2 (one row per input, one column per coordinate),"
        " got 1 x 3; write it as a list of rows, e.g. [[...]]"
    ]


def test_key_bad_word_is_a_located_error(tmp_path: Path) -> None:
    path = _with_key(tmp_path, "minnorm")
    r = invoke("validate", path)
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [
        f"{path}:{_last_line(path)}:13: correction: expected 'min-norm' or a matrix C (a list of rows), found 'minnorm'"
    ]


FIXTURE_4DOF = ROOT / "tests" / "data" / "coupled_4dof_no_correction.yaml"
#: Hand (tests/test_correction.py): X = Jg M^-1 M_d G_perp^T = [[1, -3], [3, 1]], so
#: |X - X^T|_F / 2 = 3 sqrt 2 = 4.243 and |X|_F = sqrt 20 = 4.472.
NO_C = (
    "no C makes J_C symmetric for this M_d: Jg M^-1 M_d G_perp^T is not symmetric at q_d"
    " (|X - X^T|/2 = 4.243, |X| = 4.472); change M_d(q_d)"
)


def test_correct_when_no_c_exists_is_refused() -> None:
    r = invoke("simulate", FIXTURE_4DOF, "--correct")
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [f"{FIXTURE_4DOF}: cannot correct: {NO_C}"]


def test_key_min_norm_when_no_c_exists_is_located(tmp_path: Path) -> None:
    path = tmp_path / "c4.yaml"
    path.write_text(FIXTURE_4DOF.read_text().rstrip("\n") + "\ncorrection: min-norm\n")
    r = invoke("controller", path)
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [f"{path}:{_last_line(path)}:13: correction: min-norm: {NO_C}"]
    r = invoke("validate", path)
    assert r.exit_code == 0  # a warning, not a failed model check: the file's model is sound
    assert "!  correction          min-norm: no C makes J_C symmetric for this M_d: Jg M^-1 M_d G_perp^T is not" in r.stdout.splitlines()
