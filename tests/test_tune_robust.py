"""Robust tuning (issue 20 item 4): ``tune --perturb / --actuator-gain`` maximizes the worst-case decay rate.

The reported worst case is checked by a second route, ``check --correct --perturb`` on the
written file over the same box points, and at its worst point by tests/oracle.py's
independent sympy linearization of the perturbed plant under the nominal law (it never
imports idapbc_cli).  The robust design is compared with the nominal-tuned design on the
same box: its worst case is no worse.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

import oracle
import pytest
import sympy as sp
import yaml
from conftest import validate_document
from typer.testing import CliRunner

from idapbc_cli.cli import app
from idapbc_cli.design.tune import tuned_text

ROOT = Path(__file__).resolve().parents[1]
CART = ROOT / "systems" / "cart_pole.yaml"
BOX = ["M_c=-5%:+5%"]  # at +-10% of the cart mass no design is hurwitz over the box
SAMPLES = 16
EFFORT = ["--maxiter", "30", "--samples", str(SAMPLES)]


def run(*args: object) -> tuple[int, str, str]:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


@cache
def robust_tune() -> tuple[dict[str, Any], str]:
    """The robust tune of the cart-pole over M_c +-5% (JSON, written file's text)."""
    out = Path("/tmp") / f"idapbc_tune_robust_{id(run)}.yaml"
    code, stdout, _ = run("tune", CART, "--correct", "--perturb", BOX[0], *EFFORT, "--json", "-o", out)
    assert code == 0, stdout
    text = out.read_text()
    out.unlink()
    return json.loads(stdout), text


@cache
def nominal_tune() -> str:
    out = Path("/tmp") / f"idapbc_tune_nominal_{id(run)}.yaml"
    code, stdout, _ = run("tune", CART, "--correct", "--maxiter", "30", "-o", out)
    assert code == 0, stdout
    text = out.read_text()
    out.unlink()
    return text


def _check_worst(text: str, tmp_path: Path, name: str) -> dict[str, Any]:
    f = tmp_path / name
    f.write_text(text)
    code, stdout, _ = run("check", "--correct", f, "--perturb", BOX[0], "--samples", SAMPLES, "--json")
    assert code in (0, 1), stdout
    box: dict[str, Any] = json.loads(stdout)["robustness"]["box"]
    return box


def test_reported_worst_case_is_checks_worst_max_re_on_the_written_file(tmp_path: Path) -> None:
    doc, text = robust_tune()
    validate_document(doc, "tune")
    rob = doc["robust"]
    assert doc["status"] == "tuned" and rob["hurwitz"] and rob["check_verdict"] == "pass"
    assert rob["points"] == 2 + SAMPLES and rob["vertices"] == 2
    assert rob["worst_max_re"] == pytest.approx(-rob["worst_sigma"], rel=1e-12)
    # Second route: check --perturb on the written file, over the same points.
    box = _check_worst(text, tmp_path, "robust.yaml")
    assert box["verdict"] == "pass" and box["points"] == rob["points"]
    assert rob["worst_max_re"] == pytest.approx(box["worst_max_re"], rel=1e-9, abs=1e-12)
    assert box["worst_at"] == pytest.approx(rob["worst_at"])
    # The nominal decay rate beside it is the verified design's sigma, and no worse than the worst case.
    assert rob["nominal_sigma"] == pytest.approx(doc["tuned"]["sigma"], rel=1e-9)
    assert rob["nominal_sigma"] >= rob["worst_sigma"] - 1e-12


def test_worst_case_matches_the_independent_linearization(tmp_path: Path) -> None:
    doc, text = robust_tune()
    f = tmp_path / "robust.yaml"
    f.write_text(text)
    gains = {str(k): sp.Rational(str(v)) for k, v in yaml.safe_load(text)["gains"].items()}
    C = oracle.correction(oracle.build(f)).C
    at = oracle.perturbed_family(f, gains, C, ("M_c",))
    worst = doc["robust"]["worst_at"]["M_c"]
    assert float(at({"M_c": sp.nsimplify(worst)}).max_re) == pytest.approx(doc["robust"]["worst_max_re"], rel=1e-7)


def test_robust_design_is_no_worse_over_the_box_than_the_nominal_tuned_one(tmp_path: Path) -> None:
    doc, _ = robust_tune()
    nominal_box = _check_worst(nominal_tune(), tmp_path, "nominal.yaml")
    assert doc["robust"]["worst_max_re"] <= nominal_box["worst_max_re"] + 1e-9
    # and the start's worst case (reported beside) is no better than the tuned one
    assert doc["robust"]["start_worst_sigma"] <= doc["robust"]["worst_sigma"]


def test_no_hurwitz_worst_case_is_said_clearly_with_exit_1(tmp_path: Path) -> None:
    """With the actuator at 0.8 the cart-pole's law leaves a fifth of gravity uncancelled (issue 20)."""
    out = tmp_path / "t.yaml"
    code, stdout, _ = run("tune", CART, "--correct", "--actuator-gain", "0.8:1.2", "--samples", "0",
                          "--maxiter", "15", "--json", "-o", out)
    assert code == 1 and not out.exists()
    doc = json.loads(stdout)
    validate_document(doc, "tune")
    rob = doc["robust"]
    assert doc["status"] == "not-found" and doc["tuned"] is None
    assert "no design within the bounds has a hurwitz worst case" in doc["message"]
    assert not rob["hurwitz"] and rob["check_verdict"] == "fail" and rob["worst_max_re"] >= 0
    assert rob["worst_at"] == {"actuator": 0.8}
    # check --perturb on the best design (written with its float values) agrees: the second route
    d = rob["design"]
    text = tuned_text(CART.read_text(), str(CART), gains={g: repr(v) for g, v in d["gains"].items()},
                      Kv=[[repr(x) for x in row] for row in d["Kv"]], correction="min-norm", params={})
    f = tmp_path / "best.yaml"
    f.write_text(text)
    code, stdout, _ = run("check", "--correct", f, "--actuator-gain", "0.8:1.2", "--samples", "0", "--json")
    box = json.loads(stdout)["robustness"]["box"]
    assert box["verdict"] == "fail" and box["worst_max_re"] == pytest.approx(rob["worst_max_re"], rel=1e-6, abs=1e-12)


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--free", "a1=0.5:2"], "cannot be combined"),
        (["--objective", "damping", "--sigma-min", "0.01"], "--objective decay"),
        (["--perturb", "nope=+10%"], "unknown parameter 'nope'"),
        (["--samples", "-1"], "--samples -1"),
    ],
)
def test_robust_tune_usage_errors(extra: list[str], needle: str) -> None:
    code, _, err = run("tune", CART, "--correct", "--perturb", "M_c=-10%:+10%", *extra)
    assert code == 2 and needle in err, err


def test_api_takes_the_box_as_check_does() -> None:
    import idapbc_cli as ip
    from idapbc_cli.base.errors import UsageError

    with pytest.raises(UsageError, match="samples=-1"):
        ip.tune(CART, correct=True, perturb=["M_c=-5%:+5%"], samples=-1)
    with pytest.raises(UsageError, match="cannot be combined"):
        ip.tune(CART, correct=True, perturb={"M_c": "-5%:+5%"}, free={"a1": (0.5, 2.0)})


def test_text_and_markdown_show_the_worst_case_beside_the_nominal_decay_rate() -> None:
    """The report's figures are the result's own (which the tests above pin against check)."""
    from idapbc_cli.analysis.check import load_system
    from idapbc_cli.analysis.robust import Box, parse_perturb
    from idapbc_cli.design.tune import TuneOptions, TuneStatus, tune_system
    from idapbc_cli.output import render_tune  # noqa: F401 - registers str() of the result

    box = Box((parse_perturb("M_c=-5%:+5%"),), (), 0)
    r = tune_system(load_system(CART, {}), TuneOptions(correct=True, maxiter=15, box=box))
    assert r.status is TuneStatus.TUNED and r.robust is not None and r.robust.points == 2
    rb = r.robust
    text, md = str(r), r._repr_markdown_()
    line = f"worst-case sigma {rb.worst_sigma:.4g}"
    assert line in text and line in md
    assert f"nominal sigma {rb.nominal_sigma:.4g}" in text
    assert "check --perturb on the design: robust pass" in text
    assert rb.worst_at == {"M_c": pytest.approx(2.85)}
