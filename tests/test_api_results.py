"""What a notebook user gets from the API: short reprs, the SweepResult, from_sympy's
signature, and the package's own errors for every bad argument (issue 22, item 5)."""

from __future__ import annotations

import dataclasses
import inspect
import sys
from pathlib import Path
from typing import Any

import pytest
import sympy as sp

import idapbc_cli as ip
from idapbc_cli.base.errors import IdapbcError, UsageError
from idapbc_cli.base.reprs import MAX_REPR, short_repr
from idapbc_cli.model import fromsympy
from idapbc_cli.sweeps.result import ColumnError, SweepResult

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = ROOT / "systems"
PENDUBOT = SYSTEMS / "pendubot.yaml"

#: Bound (15) of the paper's Pendubot, by hand (tests/test_closed_loop.py): 2444.46.
K_STAR = 16900 / (25 / 81 * -550 + 1 * -290 - 2 * 5 / 9 * -420)
#: The corrected bound of the Pendubot, by hand (tests/test_check_correct.py).
K_CORRECTED = 36855 / 53


@pytest.fixture(scope="module")
def pendubot() -> ip.System:
    return ip.load(PENDUBOT)


# ---------------------------------------------------------------------------- repr


def _reprs(obj: Any, depth: int = 0) -> list[tuple[str, str]]:
    """(class name, repr) of ``obj`` and of every dataclass reachable from it."""
    out: list[tuple[str, str]] = []
    if depth > 6:
        return out
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out.append((type(obj).__name__, repr(obj)))
        for f in dataclasses.fields(obj):
            out += _reprs(getattr(obj, f.name), depth + 1)
    elif isinstance(obj, list | tuple):
        for x in obj:
            out += _reprs(x, depth + 1)
    elif isinstance(obj, dict):
        for x in obj.values():
            out += _reprs(x, depth + 1)
    return out


def test_repr_of_a_check_names_verdict_case_bound_and_max_re(pendubot: ip.System) -> None:
    r = ip.check(pendubot)
    assert r.linearization is not None and r.linearization.max_real_part > 0  # unstable at the probe
    text = repr(r)
    assert len(text) <= MAX_REPR, text  # it was 3,762 characters
    assert text.startswith(
        f"CheckResult('pendubot', verdict=fail, reason='unstable', case='A1', bound='k > {K_STAR:.6g}',"
        f" max_re={r.linearization.max_real_part:.6g}"
    ), text


def test_repr_of_a_corrected_check_shows_the_corrected_figures(pendubot: ip.System) -> None:
    r = ip.check(pendubot, correct=True)
    text = repr(r)
    assert len(text) <= MAX_REPR
    assert text.startswith(
        f"CheckResult('pendubot', verdict=pass, reason='hurwitz', paper=fail, case='A1', bound='k > {K_CORRECTED:.6g}',"
    ), text
    assert r.correction is not None
    corr = repr(r.correction)
    assert len(corr) <= MAX_REPR
    # C = [1300/53, -2340/53], derived by hand in tests/test_check_correct.py
    assert corr.startswith("CorrectionAnalysis(verdict='pass', reason='hurwitz', exists=True, C=[[1300/53, -2340/53]]"), corr
    assert f"bound='k > {K_CORRECTED:.6g}'" in corr


@pytest.mark.parametrize(
    ("path", "kw", "classes"),
    [
        (SYSTEMS / "pendubot.yaml", {"correct": True}, {"CorrectionAnalysis", "Correction", "TwoByTwo", "Linearization"}),
        (SYSTEMS / "cable_robot.yaml", {}, {"LmiResult", "FinslerResult", "MarginalMode"}),
        (SYSTEMS / "acrobot.yaml", {"correct": True}, {"Warning_", "ExactBound", "GainBound"}),
        (ROOT / "tests" / "data" / "coupled_4dof_no_correction.yaml", {"correct": True}, {"TargetInertia"}),
        (ROOT / "tests" / "data" / "marginal_rounding.yaml", {"scan": True}, {"ScanResult", "Interval"}),
        (ROOT / "tests" / "data" / "iwp_vdn.yaml", {}, {"Classical"}),
    ],
)
def test_every_result_reachable_from_a_check_has_a_short_repr(path: Path, kw: dict[str, Any], classes: set[str]) -> None:
    """Each of these reprs was the dataclass's own: 246 to 3,762 characters (matrices, spectra, sentences)."""
    r = ip.check(path, **kw)
    found = _reprs(r)
    assert {"CheckResult", "ConditionMatrices", "Check"} | classes <= {n for n, _ in found}
    long = [(n, len(t)) for n, t in found if len(t) > MAX_REPR]
    assert not long, long


def test_repr_of_the_lmi_and_controller_results(pendubot: ip.System) -> None:
    r = ip.check(SYSTEMS / "cable_robot.yaml")
    assert r.lmi is not None
    text = repr(r.lmi)
    assert len(text) <= MAX_REPR and text.startswith("LmiResult(outcome=feasible, objective=min_gain, gains=(")
    code = ip.controller(pendubot, lang="python", gains={"k": 3000})
    text = repr(code)
    assert len(text) <= MAX_REPR, text  # the source alone is thousands of characters
    assert text.startswith("ControllerCode('pendubot', lang=python, verdict=fail, gains={k: 3000}, corrected=False")
    assert f"source='{len(code.source)} characters'" in text
    assert len(repr(code.verdict)) <= MAX_REPR and repr(code.verdict).startswith("LawVerdict(verdict=fail")


def _results() -> list[tuple[str, Any]]:
    """(ip name of its type, result) for each ip.* function that returns a result."""
    pendubot = ip.load(PENDUBOT)
    return [
        ("System", pendubot),
        ("CheckResult", ip.check(pendubot, correct=True)),
        ("SweepResult", ip.sweep(pendubot, {"k": [3000.0]})),
        ("LinearModel", ip.linearize(SYSTEMS / "cable_robot.yaml")),  # marginal: with its named modes
        ("LinearModel", ip.linearize(pendubot, correct=True)),
        ("Simulation", ip.simulate(pendubot, correct=True, horizon=1.0, samples=11)),
        # hurwitz: the Lyapunov estimate is available (its P is 4 x 4)
        ("RegionResult", ip.region(pendubot, correct=True, grid={"q1": [-0.05, 0.05], "q2": [0.0]}, horizon=2.0)),
        ("ControllerCode", ip.controller(pendubot, lang="python", gains={"k": 3000})),
    ]


def test_every_result_type_of_the_api_is_an_ip_name() -> None:
    """``isinstance(ip.linearize(...), ip.LinearModel)``: each result's type (and the error
    ip.linearize raises) is a name of the package, in ``__all__`` and ``dir(ip)``.  Before,
    LinearModel, Simulation, RegionResult, ControllerCode and NotLinearizable were not."""
    for name, result in _results():
        assert type(result) is getattr(ip, name), name
        assert name in ip.__all__ and name in dir(ip), name
    assert issubclass(ip.NotLinearizable, ip.IdapbcError) and "NotLinearizable" in ip.__all__
    with pytest.raises(ip.NotLinearizable):
        ip.linearize(ip.load(PENDUBOT, set={"a1": None}))
    assert sorted(ip.__all__) == ip.__all__ and {n for n in ip.__all__ if n[0].isupper()} <= set(dir(ip))
    for name in ip.__all__:
        assert getattr(ip, name) is not None, name


def test_every_result_reachable_from_the_api_has_a_short_repr() -> None:
    """Each result of ip.*, and every dataclass in it, has a repr of at most 200 characters
    (issue 22); the SimulationResult in a Simulation was 474 characters, the LyapunovEstimate
    in a RegionResult 449 (its P spelled out)."""
    found: list[tuple[str, str]] = []
    for name, result in _results():
        # a System's spec is the parsed file (its reprs are the dataclasses'; not a result): its own repr only
        found += [(name, repr(result))] if name == "System" else _reprs(result)
        if name not in ("System", "ControllerCode"):
            assert str(result).strip() and result._repr_markdown_().strip(), name
    assert {"SimulationResult", "LyapunovEstimate", "Correction", "MarginalMode"} <= {n for n, _ in found}
    long = [(n, len(t)) for n, t in found if len(t) > MAX_REPR]
    assert not long, long


def test_a_robust_tune_and_everything_in_it_have_short_reprs(tmp_path: Path) -> None:
    """ip.tune over an uncertainty box: TuneResult, its TuneDesigns and its TuneRobust stay
    within 200 characters (TuneRobust's dataclass repr was 375: the whole design and box)."""
    import shutil

    f = tmp_path / "inertia_wheel.yaml"
    shutil.copy(SYSTEMS / "inertia_wheel.yaml", f)  # tune writes the tuned gains back
    res = ip.tune(f, correct=True, perturb=["m3=-10%:+10%"], samples=8)
    assert res.status == "tuned" and res.robust is not None
    found = _reprs(res)
    assert {"TuneResult", "TuneDesign", "TuneRobust"} <= {n for n, _ in found}
    long = [(n, len(t)) for n, t in found if len(t) > MAX_REPR]
    assert not long, long
    # m3 +-10%: 2 vertices and 8 interior points; the worst case is below the nominal decay rate
    text = repr(res.robust)
    assert text.startswith("TuneRobust(worst_sigma=") and "points=10" in text and "box='m3=-10%:+10%'" in text
    assert res.robust.worst_sigma < res.robust.nominal_sigma


def test_short_repr_drops_what_does_not_fit() -> None:
    fields = [(f"f{i}", "x" * 40) for i in range(10)]  # 10 fields of 45 characters each (fN='...')
    text = short_repr("Thing", fields)
    assert len(text) <= MAX_REPR and text.endswith(", ...)")
    # 'Thing(' + k fields joined by ', ' + ', ...)' = 6 + 45 k + 2 (k - 1) + 6 <= 200: k = 4, 198 characters
    assert text.count("=") == 4 and len(text) == 6 + 4 * 45 + 3 * 2 + 6
    assert short_repr("Thing", [("a", 1.0), ("b", None), ("c", "z")]) == "Thing(a=1, c='z')"
    assert len(short_repr("T", [("a", "y" * 300)])) <= MAX_REPR  # one long text is cut


# ---------------------------------------------------------------------------- SweepResult


def test_sweep_result_columns_len_rows(pendubot: ip.System) -> None:
    # k = 600 < 36855/53 fails (8) with beta_C; k = 700 passes (tests/test_check_correct.py)
    res = ip.sweep(pendubot, {"k": [600.0, 700.0]}, linearize=True, correct=True)
    assert isinstance(res, SweepResult) and isinstance(res, ip.SweepResult)
    assert len(res) == 2
    assert res.columns[:4] == ("index", "k", "verdict", "reason")
    assert "C_1_1" in res.columns and "C_1_1" in res and "nope" not in res
    assert res["k"].tolist() == [600.0, 700.0]
    rows = list(res)
    assert [row["verdict"] for row in rows] == ["fail", "pass"]
    assert [row["reason"] for row in rows] == ["gains-violate", "hurwitz"]
    assert set(rows[0]) == set(res.columns) and isinstance(rows[0]["k"], float) and isinstance(rows[0]["index"], int)
    assert rows[1]["C_1_1"] == pytest.approx(1300 / 53)
    assert res.counts() == {"pass": 1, "fail": 1}
    text = repr(res)
    assert len(text) <= MAX_REPR and text.startswith("SweepResult('pendubot', 2 points, columns [index, k, verdict")
    assert text.endswith(": pass 1, fail 1)"), text
    with pytest.raises(ValueError, match="read-only"):
        res["k"][0] = 1.0  # frozen: the columns cannot change under the result
    copy = res.to_dict()
    copy["k"][0] = 1.0
    assert res["k"][0] == 600.0


def test_sweep_result_refuses_an_unknown_column_by_name(pendubot: ip.System) -> None:
    res = ip.sweep(pendubot, {"k": [3000.0]})
    with pytest.raises(ColumnError, match=r"result\['nope'\]: expected a column name \(index, k, verdict") as info:
        res["nope"]
    assert isinstance(info.value, UsageError) and isinstance(info.value, KeyError)


def test_sweep_result_to_pandas_and_polars(pendubot: ip.System) -> None:
    res = ip.sweep(pendubot, {"k": [600.0, 700.0, 2 * K_CORRECTED]}, linearize=True, correct=True)
    df = res.to_pandas()
    assert list(df.columns) == list(res.columns) and len(df) == 3
    assert df["verdict"].tolist() == ["fail", "pass", "pass"]
    assert str(df["feasible"].dtype) == "boolean" and df["k"].tolist() == [600.0, 700.0, 2 * K_CORRECTED]
    pl_df = res.to_polars()
    assert pl_df.columns == list(res.columns) and pl_df.height == 3
    assert pl_df["reason"].to_list() == ["gains-violate", "hurwitz", "hurwitz"]
    assert str(pl_df["gains_ok"].dtype) == "Boolean" and pl_df["gains_ok"].to_list() == [False, True, True]


@pytest.mark.parametrize(("method", "package"), [("to_pandas", "pandas"), ("to_polars", "polars")])
def test_sweep_result_names_the_missing_package(
    pendubot: ip.System, monkeypatch: pytest.MonkeyPatch, method: str, package: str
) -> None:
    res = ip.sweep(pendubot, {"k": [3000.0]})
    monkeypatch.setitem(sys.modules, package, None)  # import fails as when not installed
    with pytest.raises(UsageError, match=rf"{method}\(\) needs {package}, which is not installed: pip install {package}"):
        getattr(res, method)()


def test_sweep_result_markdown_and_html_show_a_few_rows(pendubot: ip.System) -> None:
    res = ip.sweep(pendubot, {"k": [1000.0 * i for i in range(1, 8)]})
    md = res._repr_markdown_().splitlines()
    assert md[0] == "**Sweep of pendubot**: 7 points; the first 5 shown."
    table = [line for line in md if line.startswith("|")]
    assert len(table) == 2 + 5  # header, rule, 5 rows
    assert table[0] == "| " + " | ".join(res.columns) + " |"
    assert table[2].startswith("| 0 | 1000 | ")
    html = res._repr_html_()
    assert html.count("<tr>") == 1 + 5 and html.count("<th>") == len(res.columns)
    small = ip.sweep(pendubot, {"k": [3000.0]})
    assert small._repr_markdown_().splitlines()[0] == "**Sweep of pendubot**: 1 point."


# ---------------------------------------------------------------------------- from_sympy


def test_from_sympy_has_an_explicit_signature() -> None:
    sig = inspect.signature(ip.System.from_sympy)
    ref = inspect.signature(fromsympy.system_fields)
    kinds = {p.kind for p in sig.parameters.values()}
    assert inspect.Parameter.VAR_POSITIONAL not in kinds and inspect.Parameter.VAR_KEYWORD not in kinds
    assert list(sig.parameters) == list(ref.parameters) == [
        "q", "M", "V", "G", "Md", "Md_inv", "invariants", "qd", "Kv", "J2", "G_perp", "Vdn", "params", "p", "gains",
        "name",
    ]
    for name, p in sig.parameters.items():
        assert (p.kind, p.default) == (ref.parameters[name].kind, ref.parameters[name].default), name
    doc = inspect.getdoc(ip.System.from_sympy) or ""
    for section in ("Parameters\n----------", "Returns\n-------", "Raises\n------"):
        assert section in doc
    for name in sig.parameters:
        assert name in doc, name


def test_from_sympy_passes_every_argument_on() -> None:
    """Each keyword reaches the builder: a name, gains and qd given by keyword are the system's."""
    q1, q2, g = sp.symbols("q1 q2 g")
    s = ip.System.from_sympy(
        [q1, q2], sp.eye(2), g * sp.cos(q2), sp.Matrix([[1], [0]]), Md=sp.Matrix([[2, 1], [1, 3]]),
        invariants=[(3 * q1 - q2, "k")], params={g: sp.Rational(981, 100)}, gains={"k": 5}, name="toy",
        qd={q1: 0, q2: 0},
    )
    assert s.name == "toy" and s.gain_names == ("k",)
    with pytest.raises(IdapbcError, match="exactly one of Md and Md_inv"):
        ip.System.from_sympy([q1, q2], sp.eye(2), g * sp.cos(q2), sp.Matrix([[1], [0]]), Md=sp.eye(2),
                             Md_inv=sp.eye(2), invariants=[(q1, "k")], params={g: 1})


# ---------------------------------------------------------------------------- the package's errors


BAD_SWEEP = [
    # chunk=0 raised a bare ValueError from range(); chunk=-3 an IndexError
    ({"chunk": 0}, r"^chunk: expected a whole number of points >= 1, got 0$"),
    ({"chunk": -3}, r"^chunk: expected a whole number of points >= 1, got -3$"),
    ({"chunk": 2.5}, r"^chunk: expected a whole number of points >= 1, got 2\.5$"),
    ({"chunk": True}, r"^chunk: expected a whole number of points >= 1, got True$"),
    ({"grid": 5}, r"^grid: expected a mapping of name to values \(a dict\) or grid texts .*, got 5$"),
    ({"grid": "k=1:2:3"}, r"^grid: expected a mapping .*, got 'k=1:2:3'$"),
    ({"grid": {"k": ["a"]}}, r"^grid\['k'\]: expected a list of numbers, got \['a'\] \(list\)$"),
    ({"grid": {"k": []}}, r"^grid\['k'\]: expected a non-empty list of numbers, got \[\] \(list\)$"),
    ({"grid": {"k": [[1.0, 2.0]]}}, r"^grid\['k'\]: expected a non-empty list of numbers, got \[\[1\.0, 2\.0\]\]"),
    ({"grid": {"k": [1.0, float("inf")]}}, r"^grid\['k'\]: expected finite numbers, got inf$"),
    ({"grid": {}}, r"^grid: expected at least one name, got \{\} \(dict\)$"),
    ({"grid": {1: [1.0]}}, r"^grid: expected names \(text or sympy Symbols\) as keys, got 1$"),
    ({"grid": {"zz": [1.0]}}, r"^grid: expected the name of a parameter \(c1, .*\), a gain \(k\) or Kv / Kv\[i,j\] of pendubot, got 'zz'$"),
    ({"system": 5}, r"^system: expected a System \(ip\.load, System\.from_sympy\) or a file name, got 5$"),
    ({"gains": [1]}, r"^gains: expected a mapping of name to value \(a dict\), got \[1\] \(list\)$"),
    ({"linearize": "yes"}, r"^linearize: expected True or False, got 'yes'$"),
    ({"correct": 1}, r"^correct: expected True or False, got 1$"),
    # kv= was dropped without a word when Kv (Kv = x I) was swept too
    ({"grid": {"Kv": [1.0]}, "kv": 2, "linearize": True}, r"^grid: 'Kv' is both swept and fixed by kv=; expected one of them$"),
]


@pytest.mark.parametrize(("kw", "message"), BAD_SWEEP)
def test_bad_sweep_arguments_are_usage_errors_naming_the_argument(
    pendubot: ip.System, kw: dict[str, Any], message: str
) -> None:
    args: dict[str, Any] = {"system": pendubot, "grid": {"k": [3000.0]}}
    args.update(kw)
    with pytest.raises(UsageError, match=message):
        ip.sweep(args.pop("system"), args.pop("grid"), **args)


BAD_CHECK = [
    ({"system": 5}, r"^system: expected a System .* or a file name, got 5$"),
    ({"system": None}, r"^system: expected a System .* or a file name, got None$"),
    ({"gains": [1]}, r"^gains: expected a mapping of name to value \(a dict\), got \[1\] \(list\)$"),
    ({"gains": {1: 2}}, r"^gains: expected names \(text\) as keys, got 1$"),
    ({"lmi": "yes"}, r"^lmi: expected True or False, got 'yes'$"),
    ({"objective": "fast"}, r"^objective: expected 'min-gain', 'max-margin' or 'feasible', got 'fast'$"),
    ({"objective": "max-margin"}, r"^objective='max-margin' needs k_max .*, got k_max=None$"),
    ({"objective": "max-margin", "k_max": "a"}, r"^k_max: expected a finite number > 0, got 'a'$"),
    ({"objective": "max-margin", "k_max": -1}, r"^k_max: expected a finite number > 0, got -1$"),
    ({"scan": True, "scan_range": (5, 1)}, r"^scan_range: expected a pair \(lo, hi\) of numbers with 0 < lo < hi, got \(5, 1\)"),
    ({"scan": True, "scan_range": "a"}, r"^scan_range: expected a pair \(lo, hi\) .*, got 'a'$"),
    ({"scan": True, "scan_range": (0, 1)}, r"^scan_range: expected a finite number > 0, got 0$"),
]


@pytest.mark.parametrize(("kw", "message"), BAD_CHECK)
def test_bad_check_arguments_are_usage_errors_naming_the_argument(
    pendubot: ip.System, kw: dict[str, Any], message: str
) -> None:
    args: dict[str, Any] = {"system": pendubot}
    args.update(kw)
    with pytest.raises(UsageError, match=message):
        ip.check(args.pop("system"), **args)


def test_bad_load_arguments_are_usage_errors_naming_the_argument() -> None:
    with pytest.raises(UsageError, match=r"^path: expected a file name or a path, got 5$"):
        ip.load(5)  # type: ignore[arg-type]
    with pytest.raises(UsageError, match=r"^set: expected a mapping of name to value \(a dict\), got \[1\] \(list\)$"):
        ip.load(PENDUBOT, set=[1])  # type: ignore[arg-type]


def test_the_api_raises_no_bare_builtin_errors() -> None:
    """api.py raises the package's errors only (grep of its raise statements)."""
    text = (ROOT / "idapbc_cli" / "api.py").read_text(encoding="utf-8")
    for bare in ("raise ValueError", "raise TypeError", "raise KeyError", "raise IndexError", "raise RuntimeError"):
        assert bare not in text


BAD_CONTROLLER = [
    ({"system": 5}, r"^system: expected a System \(ip\.load, System\.from_sympy\), got int$"),
    # lang='java' was a bare ValueError ("'java' is not a valid Lang"); Kv='a' one from numpy
    ({"lang": "java"}, r"^lang: expected 'python', 'c' or 'latex', got 'java'$"),
    ({"Kv": "a"}, r"^Kv: expected a 1 x 1 matrix of numbers, got 'a'$"),
    ({"gains": [1]}, r"^gains: expected a mapping of name to value \(a dict\), got list$"),
    ({"gains": {"zz": 1}}, r"^gains: expected the gains of pendubot \(k\), got 'zz'$"),
    ({"gains": {"k": "a"}}, r"^gains\['k'\]: expected a number, got 'a'$"),
    ({"name": 5}, r"^name: expected an identifier such as pendubot \(text\), got 5$"),
    ({"correct": "yes"}, r"^correct: expected True or False, got 'yes'$"),
]


@pytest.mark.parametrize(("kw", "message"), BAD_CONTROLLER)
def test_bad_controller_arguments_are_usage_errors_naming_the_argument(
    pendubot: ip.System, kw: dict[str, Any], message: str
) -> None:
    args: dict[str, Any] = {"system": pendubot}
    args.update(kw)
    with pytest.raises(UsageError, match=message):
        ip.controller(args.pop("system"), **args)


def test_repr_of_a_system_is_short() -> None:
    s = ip.load(PENDUBOT, set={"X0": 27})
    text = repr(s)  # the dataclass's own spelled out the spec, every matrix and the potential
    assert len(text) <= MAX_REPR
    assert text.startswith("System('pendubot', n=2, m=1, gains=('k',), overrides={X0: '27'}, path="), text


# ---------------------------------------------------------------------------- exit codes belong to the CLI


def test_library_results_carry_no_exit_code(pendubot: ip.System) -> None:
    """The verdict -> exit code mapping is the CLI's (cli.exit_code); no library object has one."""
    from idapbc_cli.analysis.check import Verdict
    from idapbc_cli.base.deadline import DeadlineExpired
    from idapbc_cli.base.errors import InternalError
    from idapbc_cli.design.invariants import InvariantsResult, InvStatus
    from idapbc_cli.sweeps.merge import MergeOutcome
    from idapbc_cli.sweeps.run import SweepOutcome

    r = ip.check(pendubot)
    for obj in (r, Verdict.PASS, InvStatus.FOUND):
        assert not hasattr(obj, "exit_code"), type(obj).__name__
    for cls in (InvariantsResult, SweepOutcome, MergeOutcome, IdapbcError, InternalError, DeadlineExpired):
        assert not hasattr(cls, "exit_code"), cls.__name__
    # the notebook's markdown shows the verdict without a command's exit code
    assert "**FAIL**: " in r._repr_markdown_() and "exit code" not in r._repr_markdown_()


def test_the_cli_maps_every_outcome_to_its_documented_exit_code(pendubot: ip.System) -> None:
    """README "Exit codes": 0 pass, 1 fail, 2 invalid input, 3 inconclusive, 4 internal error."""
    from idapbc_cli.analysis.check import Verdict
    from idapbc_cli.analysis.classify import classify_raw
    from idapbc_cli.analysis.model_checks import Check, CheckStatus
    from idapbc_cli.base.deadline import DeadlineExpired
    from idapbc_cli.base.errors import InternalError, Position, Problem, SpecError
    from idapbc_cli.cli import exit_code

    assert [exit_code(v) for v in (Verdict.PASS, Verdict.FAIL, Verdict.INCONCLUSIVE)] == [0, 1, 3]
    assert exit_code(ip.check(pendubot)) == 1  # unstable at the probe (tests/test_check.py)
    assert exit_code(ip.check(pendubot, correct=True)) == 0  # the corrected loop is hurwitz
    assert exit_code(UsageError("x")) == 2
    assert exit_code(SpecError([Problem("bad", Position("f.yaml", 1, 1))])) == 2
    assert exit_code(DeadlineExpired(1.0, "start")) == 3
    assert exit_code(InternalError("x")) == 4
    ok, bad, open_ = (Check("a", s, "") for s in (CheckStatus.PASS, CheckStatus.FAIL, CheckStatus.UNDECIDED))
    assert [exit_code([ok]), exit_code([ok, open_]), exit_code([open_, bad]), exit_code([])] == [0, 3, 1, 0]
    # classify: alpha = [[1, 0], [0, 0]], beta = [[-1, 0], [0, 1]]: k > 1 (feasible); beta = -I: infeasible
    assert exit_code(classify_raw("[[1, 0], [0, 0]]", "[[-1, 0], [0, 1]]")) == 0
    assert exit_code(classify_raw("[[1, 0], [0, 0]]", "[[-1, 0], [0, -1]]")) == 1
    with pytest.raises(InternalError, match="no exit code for a str"):
        exit_code("pass")


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        # each was a bare TypeError or AttributeError ("'int' object is not iterable", "'list' object has no attribute 'items'")
        ({"q": 5}, r"^q: expected a list, got int$"),
        ({"invariants": 5}, r"^invariants: expected a list, got int$"),
        ({"p": 5}, r"^p: expected a list, got int$"),
        ({"qd": [0, 0]}, r"^qd: expected a mapping \(a dict\), got list$"),
        ({"gains": [1]}, r"^gains: expected a mapping \(a dict\), got list$"),
        ({"params": [1]}, r"^params: expected a mapping \(a dict\), got list$"),
    ],
)
def test_from_sympy_refuses_containers_of_the_wrong_kind(kw: dict[str, Any], message: str) -> None:
    q1, q2, g = sp.symbols("q1 q2 g")
    args: dict[str, Any] = {
        "q": [q1, q2], "Md": sp.Matrix([[2, 1], [1, 3]]), "invariants": [(3 * q1 - q2, "k")], "params": {g: 1},
    }
    args.update(kw)
    with pytest.raises(IdapbcError, match=message):
        ip.System.from_sympy(args.pop("q"), sp.eye(2), g * sp.cos(q2), sp.Matrix([[1], [0]]), **args)
    # a sympy Matrix of coordinates is a list of them
    s = ip.System.from_sympy(sp.Matrix([q1, q2]), sp.eye(2), g * sp.cos(q2), sp.Matrix([[1], [0]]),
                             Md=sp.Matrix([[2, 1], [1, 3]]), invariants=[(3 * q1 - q2, "k")], params={g: 1})
    assert s.n == 2


def test_sweep_grid_names_may_be_sympy_symbols(pendubot: ip.System) -> None:
    """A gain's Symbol names its column, as before (the keys were passed through str())."""
    res = ip.sweep(pendubot, {sp.Symbol("k"): [3000.0]})
    assert res.columns[:2] == ("index", "k") and res["k"].tolist() == [3000.0]
