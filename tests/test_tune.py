"""Tests of ``idapbc tune`` and ``ip.tune`` (issue 19, items 3 and 4).

Every tuned figure is compared with a second computation in tests/oracle.py, which
never imports idapbc_cli: the corrected closed loop A_cl and condition (8) with
beta_C are rebuilt there from the file with plain sympy and numpy, and a dense log
grid over (k, Kv) gives the decay rate tune must reach (within 1%, issue 19,
"Figures to reach").  The bounds of the grid are derived from the oracle's own
corrected bound, and the test asserts that tune searched the same box.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import oracle
import pytest
import sympy as sp
import yaml
from conftest import validate_document
from typer.testing import CliRunner

from idapbc_cli.analysis.check import load_system
from idapbc_cli.cli import app
from idapbc_cli.design.tune import TuneObjective, TuneOptions, TuneStatus, tune_system

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
ONE_GAIN = ["acrobot", "ball_beam", "cart_pole", "inertia_wheel", "pendubot"]
MARGIN = 1e-3


def run(*args: object) -> tuple[int, str, str]:
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    return r.exit_code, r.stdout, r.stderr


def _written(text: str) -> tuple[dict[str, sp.Rational], sp.Rational, sp.Matrix | None]:
    """Gains, the scalar Kv and an explicit C as the tuned file writes them (exact text)."""
    doc = yaml.safe_load(text)
    gains = {str(k): sp.Rational(str(v)) for k, v in doc["gains"].items()}
    kv = sp.Rational(str(doc["Kv"][0][0]))
    corr = doc.get("correction")
    C = sp.Matrix([[sp.Rational(str(x)) for x in row] for row in corr]) if isinstance(corr, list) else None
    return gains, kv, C


@pytest.fixture(scope="module")
def tuned_one_gain() -> dict[str, object]:
    """``tune --correct`` of every bundled design (the one-gain ones and the two LMI ones)."""
    return {
        f.stem: tune_system(load_system(f), TuneOptions(correct=True)) for f in sorted(SYSTEMS.glob("*.yaml"))
    }


@pytest.mark.parametrize("name", ONE_GAIN)
def test_one_gain_tune_reaches_the_dense_grid(name: str, tuned_one_gain: dict[str, object]) -> None:
    res = tuned_one_gain[name]
    assert res.status is TuneStatus.TUNED and res.verdict == "pass"
    o = oracle.build(SYSTEMS / f"{name}.yaml")
    c = oracle.correction(o)
    kstar = float(c.bounds["k"])
    # The box: (1 + margin) k* up to 100 times the probe 2 k* (the oracle's own bound).
    lo, hi = res.bounds["k"]
    assert lo == pytest.approx((1 + MARGIN) * kstar, rel=1e-9)
    assert hi == pytest.approx(200 * kstar, rel=1e-9)
    assert res.bounds["Kv"] == (0.01, 100.0)
    grid_sigma, at_k, at_kv = oracle.decay_grid(o, c.C, {"k": (lo, hi)}, (0.01, 100.0), 300)
    assert grid_sigma > 0
    assert res.tuned.sigma >= 0.99 * grid_sigma, (res.tuned.sigma, grid_sigma, at_k, at_kv)
    # The reported figure is the true decay rate of the written design (oracle's A_cl, exact text).
    gains, kv, C = _written(res.yaml)
    assert C is None  # min-norm: the oracle's own C
    sig, ok = oracle.decay_rates(o, {"k": np.array([float(gains["k"])])}, np.array([float(kv)]), c.C)
    assert ok[0]
    assert res.tuned.sigma == pytest.approx(float(sig[0]), rel=1e-7)
    assert -res.max_re == pytest.approx(float(sig[0]), rel=1e-7)
    # ... and it is far better than the starting design (issue 19: 6.5x to 24x).
    assert res.tuned.sigma > 5 * res.start.sigma
    assert float(gains["k"]) >= (1 + MARGIN) * kstar * (1 - 1e-12)


@pytest.mark.parametrize("name", ["pendubot", "acrobot"])
def test_free_correction_is_at_least_as_good(name: str, tuned_one_gain: dict[str, object]) -> None:
    fixed = tuned_one_gain[name]
    free = tune_system(load_system(SYSTEMS / f"{name}.yaml"), TuneOptions(free_correction=True))
    assert free.status is TuneStatus.TUNED and free.variables[-1] == "z1"
    assert free.tuned.sigma >= fixed.tuned.sigma * (1 - 1e-9)
    # The written C keeps J_C symmetric exactly (oracle: M M_d^-1 (D + G C)), and (8)
    # with beta_C holds at the written gains; the decay rate is the oracle's.
    o = oracle.build(SYSTEMS / f"{name}.yaml")
    gains, kv, C = _written(free.yaml)
    assert C is not None
    JC = (o.M * o.Md_inv * (o.D + o.G * C)).applyfunc(sp.nsimplify)
    assert (JC - JC.T).applyfunc(sp.simplify) == sp.zeros(o.n, o.n)
    sig, ok = oracle.decay_rates(o, {"k": np.array([float(gains["k"])])}, np.array([float(kv)]), C)
    assert ok[0] and free.tuned.sigma == pytest.approx(float(sig[0]), rel=1e-7)


def test_output_file_passes_check_with_the_tuned_rate(tmp_path: Path) -> None:
    src = SYSTEMS / "pendubot.yaml"
    out = tmp_path / "tuned.yaml"
    code, text, err = run("tune", src, "--correct", "-o", out, "--json")
    assert code == 0, err
    doc = json.loads(text)
    assert validate_document(doc) == "idapbc.tune/1"
    code, ctext, _ = run("check", out, "--correct", "--json")
    assert code == 0
    check = json.loads(ctext)
    assert check["verdict"] == "pass"
    max_re = check["correction"]["linearization"]["max_real_part"]
    assert -float(max_re) == pytest.approx(doc["tuned"]["sigma"], rel=1e-9)
    # Comments and every line of the original stay; only the three keys are added.
    old = src.read_text().splitlines()
    new = out.read_text().splitlines()
    assert new[: len(old)] == old
    assert [ln.split(":")[0] for ln in new[len(old) :]] == ["gains", "Kv", "correction"]
    # The oracle reads the written file itself and finds the same decay rate.
    o = oracle.build(out)
    sig, ok = oracle.decay_rates(o, {"k": np.array([float(o.file_gains["k"])])}, np.array([float(o.Kv[0, 0])]),
                                 oracle.correction(o).C)
    assert ok[0] and float(sig[0]) == pytest.approx(doc["tuned"]["sigma"], rel=1e-7)


def test_free_parameter_written_in_place(tmp_path: Path) -> None:
    out = tmp_path / "tuned.yaml"
    # X0 < b1^2 / a1 = 25 makes M_d^-1(q_d) indefinite: those candidates fail the model check Md_pd.
    code, text, err = run("tune", SYSTEMS / "pendubot.yaml", "--correct", "--free", "X0=10:40", "-o", out, "--json")
    assert code == 0, err
    doc = json.loads(text)
    x0 = doc["tuned"]["params"]["X0"]
    assert 25 < x0 <= 40
    line = next(ln for ln in out.read_text().splitlines() if ln.strip().startswith("X0:"))
    assert line.endswith("# not printed: (M_d^-1)_22 at q_d; 27 reproduces the paper's beta; needs a1*X0 > b1**2")
    o = oracle.build(out)  # M_d, the invariant and beta at the written X0
    sig, ok = oracle.decay_rates(o, {"k": np.array([float(o.file_gains["k"])])}, np.array([float(o.Kv[0, 0])]),
                                 oracle.correction(o).C)
    assert ok[0] and float(sig[0]) == pytest.approx(doc["tuned"]["sigma"], rel=1e-7)
    # Searching X0 too can only do better than X0 = 27 (it contains that design).
    fixed = oracle.build(SYSTEMS / "pendubot.yaml")
    c = oracle.correction(fixed)
    kstar = float(c.bounds["k"])
    grid, _, _ = oracle.decay_grid(fixed, c.C, {"k": ((1 + MARGIN) * kstar, 200 * kstar)}, (0.01, 100.0), 200)
    assert doc["tuned"]["sigma"] >= 0.99 * grid


def test_vtol_without_gains_reaches_a_three_dimensional_grid(tmp_path: Path) -> None:
    f = tmp_path / "vtol.yaml"
    f.write_text("".join(ln for ln in (SYSTEMS / "vtol.yaml").read_text().splitlines(True) if not ln.startswith("gains:")))
    res = tune_system(load_system(f), TuneOptions(correct=True, kv_max=100.0))
    assert res.status is TuneStatus.TUNED
    o = oracle.build(f)
    c = oracle.correction(o)
    lo1, hi1 = res.bounds["k1"]
    lo2, hi2 = res.bounds["k2"]
    assert lo1 == pytest.approx((1 + MARGIN) * float(c.bounds["k1"]), rel=1e-9)
    assert lo2 == pytest.approx(1e-6 * hi2, rel=1e-9) and hi1 == hi2
    grid, _, _ = oracle.decay_grid(o, c.C, {"k1": (lo1, hi1), "k2": (lo2, hi2)}, (0.01, 100.0), 40)
    assert res.tuned.sigma >= 0.99 * grid
    gains, kv, _ = _written(res.yaml)
    sig, ok = oracle.decay_rates(o, {g: np.array([float(v)]) for g, v in gains.items()}, np.array([float(kv)]), c.C)
    assert ok[0] and res.tuned.sigma == pytest.approx(float(sig[0]), rel=1e-7)
    assert res.start.sigma < 1e-4  # the probe k2 = 3.3e-5 decays in hours (issue 19)


def test_damping_objective_keeps_the_floor() -> None:
    system = load_system(SYSTEMS / "inertia_wheel.yaml")
    res = tune_system(system, TuneOptions(correct=True, objective=TuneObjective.DAMPING, sigma_min=0.5))
    assert res.status is TuneStatus.TUNED
    o = oracle.build(SYSTEMS / "inertia_wheel.yaml")
    c = oracle.correction(o)
    gains, kv, _ = _written(res.yaml)
    sig, ok, ev = oracle.decay_rates(o, {"k": np.array([float(gains["k"])])}, np.array([float(kv)]), c.C,
                                     with_spectra=True)
    zeta = float(np.min(-ev.real / np.abs(ev)))
    assert ok[0] and float(sig[0]) >= 0.5
    assert res.tuned.zeta_min == pytest.approx(zeta, rel=1e-7)
    # No grid point with sigma >= 0.5 is better damped (by more than 1%).
    lo, hi = res.bounds["k"]
    K, V = (a.ravel() for a in np.meshgrid(np.geomspace(lo, hi, 200), np.geomspace(0.01, 100, 200), indexing="ij"))
    s, okg, evg = oracle.decay_rates(o, {"k": K}, V, c.C, with_spectra=True)
    z = np.min(-evg.real / np.abs(evg), axis=1)
    best = float(np.max(np.where(okg & (s >= 0.5), z, -np.inf)))
    assert res.tuned.zeta_min >= best - 0.01


def test_same_input_same_output() -> None:
    system = load_system(SYSTEMS / "inertia_wheel.yaml")
    a = tune_system(system, TuneOptions(correct=True)).as_dict()
    b = tune_system(system, TuneOptions(correct=True)).as_dict()
    a.pop("seconds")
    b.pop("seconds")
    assert a == b


def test_deadline_is_an_honest_inconclusive() -> None:
    code, out, err = run("tune", SYSTEMS / "vtol.yaml", "--correct", "--deadline", "0.5")
    assert code == 3
    assert "inconclusive" in err and "deadline" in err
    assert out == ""


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--kv-form", "cubic"], "--kv-form cubic: expected scalar, diagonal or full"),
        (["--free", "nosuch=0:1"], "--free nosuch: unknown parameter"),
        (["--free", "X0=5:1"], "expected finite numbers LO < HI"),
        (["--kv-min", "10", "--kv-max", "1"], "--kv-min 10.0 must be below --kv-max 1.0"),
        (["--objective", "speed"], "--objective speed: expected decay or damping"),
    ],
)
def test_usage_errors(args: list[str], message: str) -> None:
    code, out, err = run("tune", SYSTEMS / "pendubot.yaml", "--correct", *args)
    assert code == 2
    assert message in err and "Traceback" not in err


def test_tune_schema_rejects_a_document_without_tuned() -> None:
    res = tune_system(load_system(SYSTEMS / "inertia_wheel.yaml"), TuneOptions(correct=True))
    doc = json.loads(json.dumps(res.as_dict()))
    assert validate_document(doc) == "idapbc.tune/1"
    del doc["tuned"]
    with pytest.raises(AssertionError, match="tuned"):
        validate_document(doc)


def test_api_tune_prints_well() -> None:
    import idapbc_cli as ip

    res = ip.tune(str(SYSTEMS / "inertia_wheel.yaml"), correct=True, deadline=120)
    text = str(res)
    assert "decay rate sigma" in text and "start:" in text and "tuned:" in text
    assert "check on the tuned file: pass" in text
    assert res._repr_markdown_().startswith("## tune: inertia_wheel")
    short = repr(res)
    assert short.startswith("TuneResult('inertia_wheel', status=tuned, objective=decay, sigma=1.1176")
    assert len(short) <= 200 and "yaml" not in short


def _g4(x: float) -> str:
    from idapbc_cli.base.fmt import fmt_compact

    return fmt_compact(x + 0.0, 4)


def test_systems_readme_has_the_tuned_figures(tuned_one_gain: dict[str, object]) -> None:
    """systems/README.md's "Tuned designs" table: start and tuned sigma and zeta_min of every file.

    The figures are also pinned against the oracle above for the one-gain designs.
    """
    text = (SYSTEMS / "README.md").read_text()
    table = text.split("<!-- tune figures: sigma and zeta_min, start and tuned -->")[1].split("<!-- /tune figures -->")[0]
    rows = {}
    for line in table.strip().splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells
    assert set(rows) == set(tuned_one_gain)
    for name, res in tuned_one_gain.items():
        cells = rows[name]
        assert res.status is TuneStatus.TUNED
        assert cells[1] == _g4(res.start.sigma), name
        assert cells[2] == _g4(res.start.zeta_min), name
        assert cells[4] == f"**{_g4(res.tuned.sigma)}**", name
        assert cells[6] == _g4(res.tuned.zeta_min), name
        gains = ", ".join(f"{g} = {v}" for g, v in res.tuned.text["gains"].items())
        assert cells[3] == f"{gains}; Kv = {res.tuned.text['Kv'][0][0]} I", name


def test_tune_text_and_json_golden(tuned_one_gain: dict[str, object]) -> None:
    """How text and JSON show a tuning run (pendubot; the figures are pinned above by the oracle).

    The time taken is the one value that changes from run to run: it is set to 1.25 s here.
    Regenerate with IDAPBC_REGEN_GOLDEN=1 after an intended wording change.
    """
    import dataclasses
    import os

    from golden_noise import round_floats

    from idapbc_cli.output.render import to_json
    from idapbc_cli.output.render_tune import tune_text

    res = dataclasses.replace(tuned_one_gain["pendubot"], seconds=1.25)
    golden = Path(__file__).resolve().parent / "golden"
    text = tune_text(res).replace(str(ROOT), "ROOT")
    doc = json.loads(json.dumps(res.as_dict()).replace(str(ROOT), "ROOT"))
    assert validate_document(doc) == "idapbc.tune/1"
    for name, got in (("tune_pendubot.txt", text), ("tune_pendubot.json", to_json(round_floats(doc)) + "\n")):
        path = golden / name
        if os.environ.get("IDAPBC_REGEN_GOLDEN") == "1":
            path.write_text(got)
        assert got == path.read_text()


def test_uncorrected_pendubot_is_not_found_and_nothing_is_written(tmp_path: Path) -> None:
    """The Pendubot's paper law is unstable for every k and Kv = c (third Hurwitz determinant
    -96000 c^2/49, tests/test_check.py): tune finds nothing, says so, exits 1 and writes no file."""
    out = tmp_path / "tuned.yaml"
    code, text, err = run("tune", SYSTEMS / "pendubot.yaml", "-o", out, "--json")
    doc = json.loads(text)
    assert code == 1 and doc["status"] == "not-found" and doc["tuned"] is None
    assert doc["verification"]["verdict"] == "fail" and doc["verification"]["max_re"] > 0
    assert "no candidate within the bounds has a hurwitz linearization" in doc["message"]
    assert "--correct" in doc["message"]
    assert not out.exists() and "not written" in err


def test_tuned_file_keeps_every_other_line_and_the_comment_of_a_replaced_key(tmp_path: Path) -> None:
    """VTOL's `gains: {k1: 10, k2: 10}   # not in the paper ...` is replaced, its comment kept, every
    other line byte for byte (CRLF line endings too)."""
    from idapbc_cli.design.tune import tuned_text

    src = (SYSTEMS / "vtol.yaml").read_text().replace("\n", "\r\n")
    new = tuned_text(src, "vtol.yaml", gains={"k1": "9/2", "k2": "5"}, Kv=[["3", "0"], ["0", "3"]],
                     correction="min-norm", params={"eps": "1/3"})
    old_lines, new_lines = src.split("\r\n"), new.split("\r\n")
    gi = next(i for i, ln in enumerate(old_lines) if ln.startswith("gains:"))
    comment = old_lines[gi][old_lines[gi].index("#") :]
    assert new_lines[gi] == 'gains: {k1: "9/2", k2: "5"}   ' + comment
    ei = next(i for i, ln in enumerate(old_lines) if ln.lstrip().startswith("eps:"))
    assert new_lines[ei] == '  eps: "1/3"     # not printed: illustrative coupling coefficient epsilon'
    changed = [i for i, (a, b) in enumerate(zip(old_lines[:-1], new_lines, strict=False)) if a != b]
    assert changed == sorted([gi, ei])
    assert new_lines[len(old_lines) - 1 :] == ['Kv: [["3", "0"], ["0", "3"]]', "correction: min-norm", ""]
    doc = yaml.safe_load(new)
    assert doc["gains"] == {"k1": "9/2", "k2": "5"} and doc["correction"] == "min-norm"


def test_api_deadline_raises_and_bad_keywords_are_refused() -> None:
    import idapbc_cli as ip

    with pytest.raises(ip.DeadlineExpired, match="deadline"):
        ip.tune(str(SYSTEMS / "vtol.yaml"), correct=True, deadline=0.5)
    with pytest.raises(ip.IdapbcError, match="kv_form='cube'"):
        ip.tune(str(SYSTEMS / "pendubot.yaml"), kv_form="cube")
    with pytest.raises(ip.IdapbcError, match="free: X0=5.0:1.0: expected finite numbers LO < HI"):
        ip.tune(str(SYSTEMS / "pendubot.yaml"), free={"X0": (5, 1)})


def _k_norm_by_differences(path: Path, gains: dict[str, object], Kv: sp.Matrix, C: sp.Matrix | None) -> float:
    """|K| on (q, qdot) from central differences of the oracle's law u(q, p) at q_d, p = 0.

    u ~ u* - K (x - x_d) with x = (q, qdot) and p = M(q) qdot (tests/oracle.py writes the
    law from the file with sympy; nothing of the package is used).
    """
    sym = oracle.law_symbolic(path, gains, C, Kv)
    u = oracle.law(path, gains, C, Kv)
    qd = np.array([float(sym.qd[x]) for x in sym.q])
    Mq = np.array(sym.M.xreplace(sym.qd).evalf(30).tolist(), dtype=float)
    n, h = len(qd), 1e-6
    cols = []
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        cols.append(-(np.asarray(u(qd + e, np.zeros(n))) - np.asarray(u(qd - e, np.zeros(n)))).ravel() / (2 * h))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        cols.append(-(np.asarray(u(qd, Mq @ e)) - np.asarray(u(qd, -Mq @ e))).ravel() / (2 * h))
    return float(np.linalg.norm(np.column_stack(cols), 2))


def test_start_and_tuned_effort_match_differences_of_the_law(tmp_path: Path) -> None:
    """The |K| tune reports beside sigma and zeta_min, against the oracle's law (second route)."""
    src = SYSTEMS / "pendubot.yaml"
    out = tmp_path / "tuned.yaml"
    code, text, err = run("tune", src, "--correct", "-o", out, "--json")
    assert code == 0, err
    doc = json.loads(text)
    C0 = oracle.correction(oracle.build(src)).C
    start = _k_norm_by_differences(src, {"k": sp.Rational(2 * 36855, 53)}, sp.eye(1), C0)
    assert doc["start"]["K_norm"] == pytest.approx(start, rel=1e-5)
    gains, kv, C = _written(out.read_text())
    C = C if C is not None else oracle.correction(oracle.build(out)).C
    tuned = _k_norm_by_differences(out, gains, sp.Matrix([[kv]]), C)
    assert doc["tuned"]["K_norm"] == pytest.approx(tuned, rel=1e-5)
    assert "|K| on (q, qdot)" in run("tune", src, "--correct")[1]
