"""The shared decision core: the three check/sweep divergences, the verdict rule, internal errors.

Each divergence test failed before check and sweep shared idapbc_cli.analysis.numeric,
idapbc_cli.analysis.verdict and idapbc_cli.model.gains (sweep disagreed with check on the same
point, or accepted a gain <= 0).
"""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from idapbc_cli.analysis import lmi as lmi_mod
from idapbc_cli.analysis import numeric as num
from idapbc_cli.analysis.check import CheckOptions, check_system
from idapbc_cli.analysis.verdict import REASONS, Outcome, Reason, decide
from idapbc_cli.cli import app
from idapbc_cli.model.spec import load_spec
from idapbc_cli.model.system import build_system
from idapbc_cli.sweeps import points as pts
from idapbc_cli.sweeps import writers as wr

sw = importlib.import_module("idapbc_cli.sweeps.run")  # the module; idapbc_cli.sweeps.run is ip.sweep

check_mod = importlib.import_module("idapbc_cli.analysis.check")

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
DATA = Path(__file__).resolve().parent / "data"
runner = CliRunner()


def sweep_rows(path: Path, grids: list[str], **kw: object) -> list[dict]:
    spec = load_spec(path)
    src = pts.GridPoints([pts.parse_grid(g) for g in grids])
    first = next(iter(src.chunks((0, 1), 1)))[1]
    model = sw.prepare(spec, src.names, first_point={k: float(v[0]) for k, v in first.items()}, **kw)  # type: ignore[arg-type]
    idx, vals = next(src.chunks((0, 1), 10**6))
    return wr.as_rows(sw.evaluate(model, idx, vals))


# ------------------------------------------------------------------- divergence 1


def _inconclusive_lmi(*args: object, **kwargs: object) -> lmi_mod.LmiResult:
    return lmi_mod.LmiResult(
        outcome=lmi_mod.LmiOutcome.INCONCLUSIVE, objective=lmi_mod.Objective.MIN_GAIN,
        status="solver_error", solver="CLARABEL", gains=None, margin=1e-6,
        min_eig_verified=None, per_gain_infimum=None, reason="mocked: no verified answer",
    )


def test_given_gains_settle_feasibility_in_sweep_as_in_check(monkeypatch: pytest.MonkeyPatch) -> None:
    """Several gains, the LMI gives no verified answer, the given gains satisfy (8)."""
    monkeypatch.setattr(lmi_mod, "solve_lmi", _inconclusive_lmi)
    vtol = SYSTEMS / "vtol.yaml"
    rows = sweep_rows(vtol, ["k1=10:10:1"], gains={"k2": "10"}, linearize=True)
    res = check_system(build_system(load_spec(vtol)), CheckOptions(gains={"k1": "10", "k2": "10"}))
    # By hand: C(10, 10) > 0 at q_d (the file's own gains), so the LMI's silence does not matter.
    assert res.given_ok is True
    assert res.reason_code != "lmi-inconclusive"
    assert rows[0]["reason"] == res.reason_code
    assert rows[0]["verdict"] == res.verdict.value


# ------------------------------------------------------------------- divergence 2


def test_alpha_diagonal_zero_is_relative_to_alpha_in_sweep_as_in_check() -> None:
    """alpha_1 = e^2/1e10 with alpha_3 = 1e10: zero relative to alpha, not in absolute terms."""
    path = DATA / "tiny_alpha1.yaml"
    res = check_system(build_system(load_spec(path)), CheckOptions())
    codes = {w.code for w in res.warnings}
    assert "alpha-diagonal-zero" in codes
    row = sweep_rows(path, ["g=10:10:1"], linearize=True)[0]
    assert set(row["warnings"].split(";")) == codes


def test_two_by_two_drops_a_term_relative_to_alpha() -> None:
    # alpha = g g^T, g = (1e-5, 1e5): a1 = 1e-10 is zero relative to a3 = 1e10 (|a1| <= 1e-12 * 1e10).
    g = np.array([1e-5, 1e5])
    A = np.outer(g, g)[None]
    B = np.array([[[-1.0, 0.0], [0.0, 2.0]]])
    figs = num.two_by_two(A, B, rank_one=True)
    assert bool(figs["zero_diag"][0])


# ------------------------------------------------------------------- divergence 3


@pytest.mark.parametrize(
    "args",
    [
        ["sweep", str(SYSTEMS / "pendubot.yaml"), "--grid", "k=-5:5:11"],
        ["sweep", str(SYSTEMS / "vtol.yaml"), "--grid", "k1=1:2:2", "--gain", "k2=-1"],
        ["sweep", str(SYSTEMS / "pendubot.yaml"), "--grid", "k=0:10:3"],
    ],
)
def test_sweep_refuses_gains_that_are_not_positive(args: list[str]) -> None:
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "must be positive" in result.output
    assert ("--grid k=" in result.output) or ("--gain k2" in result.output)


def test_sweep_refuses_a_point_file_gain_that_is_not_positive(tmp_path: Path) -> None:
    pts_file = tmp_path / "p.csv"
    pts_file.write_text("k\n3000\n-1\n")
    result = runner.invoke(app, ["sweep", str(SYSTEMS / "pendubot.yaml"), "--points", str(pts_file)])
    assert result.exit_code == 2
    assert "--points" in result.output and "must be positive" in result.output


def test_check_refuses_a_gain_that_is_not_positive_naming_the_option() -> None:
    result = runner.invoke(app, ["check", str(SYSTEMS / "pendubot.yaml"), "--gain", "k=0"])
    assert result.exit_code == 2
    assert "--gain k" in result.output and "must be positive" in result.output


# ------------------------------------------------------------------- the verdict rule


def _one(**kw: object) -> tuple[Outcome, Reason]:
    base: dict[str, object] = {"model_failed": np.array([False]), "feasible": np.array([1]), "skew": np.array([True])}
    base.update(kw)
    v, r = decide(**base)  # type: ignore[arg-type]
    return Outcome(int(v[0])), REASONS[int(r[0])]


def test_verdict_rules() -> None:
    assert _one(model_failed=np.array([True])) == (Outcome.FAIL, Reason.MODEL)
    assert _one(feasible=np.array([0])) == (Outcome.FAIL, Reason.INFEASIBLE)
    assert _one(feasible=np.array([-1])) == (Outcome.INCONCLUSIVE, Reason.LMI_INCONCLUSIVE)
    assert _one(feasible=np.array([-1]), gains_ok=np.array([1])) == (Outcome.INCONCLUSIVE, Reason.NOT_SUFFICIENT)
    assert _one(feasible=np.array([-1]), gains_ok=np.array([0])) == (Outcome.FAIL, Reason.GAINS_VIOLATE)
    assert _one() == (Outcome.INCONCLUSIVE, Reason.NOT_SUFFICIENT)
    assert _one(skew=np.array([False])) == (Outcome.PASS, Reason.THEOREM_1)
    assert _one(theorem_only=True) == (Outcome.PASS, Reason.THEOREM_ONLY)
    assert _one(linearization=np.array([0])) == (Outcome.PASS, Reason.HURWITZ)
    assert _one(linearization=np.array([1])) == (Outcome.INCONCLUSIVE, Reason.MARGINAL)
    # Marginal with eta exact passes by Theorem 1 only where (4) is shown to hold.
    assert _one(linearization=np.array([1]), skew=np.array([False])) == (Outcome.INCONCLUSIVE, Reason.MARGINAL_KINETIC)
    assert _one(linearization=np.array([1]), skew=np.array([False]), kinetic=np.array([False])) == (
        Outcome.INCONCLUSIVE,
        Reason.MARGINAL_KINETIC,
    )
    assert _one(linearization=np.array([1]), skew=np.array([False]), kinetic=np.array([True])) == (
        Outcome.PASS,
        Reason.MARGINAL_EXACT,
    )
    assert _one(linearization=np.array([2])) == (Outcome.FAIL, Reason.UNSTABLE)
    assert _one(symbolic=True, feasible=np.array([-1])) == (Outcome.INCONCLUSIVE, Reason.UNDECIDED)


def test_an_undecided_model_check_never_passes() -> None:
    und = np.array([True])
    assert _one(linearization=np.array([0]), model_undecided=und) == (Outcome.INCONCLUSIVE, Reason.MODEL_UNDECIDED)
    assert _one(theorem_only=True, model_undecided=und) == (Outcome.INCONCLUSIVE, Reason.MODEL_UNDECIDED)
    # a fail stays a fail
    assert _one(linearization=np.array([2]), model_undecided=und) == (Outcome.FAIL, Reason.UNSTABLE)


def test_check_with_an_undecided_model_check_is_inconclusive(monkeypatch: pytest.MonkeyPatch) -> None:
    from idapbc_cli.analysis.model_checks import Check, CheckStatus

    real = check_mod.run_checks

    def with_undecided(system: object) -> list[Check]:
        out = list(real(system))  # type: ignore[arg-type]
        return [*out, Check("pde", CheckStatus.UNDECIDED, "mocked: simplification ran out of time")]

    monkeypatch.setattr(check_mod, "run_checks", with_undecided)
    res = check_system(build_system(load_spec(SYSTEMS / "cable_robot.yaml")), CheckOptions())
    assert res.verdict.value == "inconclusive" and res.exit_code == 3
    assert res.reason_code == "model-undecided" and "'pde' is undecided" in res.reason


# ------------------------------------------------------------------- internal errors


def _main(args: list[str], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    from idapbc_cli import cli

    monkeypatch.delenv("IDAPBC_DEBUG", raising=False)
    monkeypatch.setattr(sys, "argv", ["idapbc", *args])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    return int(exc.value.code or 0), capsys.readouterr().err


def test_float_core_disagreement_is_an_internal_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = num.exact_bound

    def off(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        feas, k = real(A, B)
        return feas, k * 1.001

    monkeypatch.setattr(num, "exact_bound", off)
    code, err = _main(["check", str(SYSTEMS / "pendubot.yaml")], monkeypatch, capsys)
    assert code == 4
    assert "internal error: the exact bound is" in err and "please report" in err


def test_linearization_disagreement_is_an_internal_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def wrong(A: np.ndarray, gains: object, Kv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(A.shape[0], dtype=np.int16), np.full(A.shape[0], -1.0)

    monkeypatch.setattr(num, "decide", wrong)
    code, err = _main(["check", str(SYSTEMS / "pendubot.yaml")], monkeypatch, capsys)
    assert code == 4 and "internal error" in err and "float core" in err


def test_unexpected_exception_exits_4_not_2(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    def boom(*args: object, **kwargs: object) -> None:
        raise ZeroDivisionError("mocked bug")

    monkeypatch.setattr(check_mod, "condition_matrices", boom)
    code, err = _main(["check", str(SYSTEMS / "pendubot.yaml")], monkeypatch, capsys)
    assert code == 4
    assert "internal error: ZeroDivisionError: mocked bug" in err and "please report" in err


def test_internal_error_in_a_subprocess_exits_4() -> None:
    """The console script itself (not the test runner's app) maps the bug to exit code 4."""
    code = (
        "import sys, numpy; from idapbc_cli import numeric as n; "
        "n.finsler = lambda a, b: numpy.array([False]); "
        f"sys.argv = ['idapbc', 'check', {str(SYSTEMS / 'cable_robot.yaml')!r}]; "
        "from idapbc_cli.cli import main; main()"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 4, proc.stderr
    assert "internal error" in proc.stderr and "Traceback" not in proc.stderr
