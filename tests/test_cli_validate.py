"""Tests of ``idapbc validate`` (and the global options) through typer's CliRunner.

typer (0.28, pinned in pyproject.toml, with its own copy of click; 0.29 alike) always
captures stdout and stderr separately (``result.stdout`` / ``result.stderr``; ``result.output`` is both
interleaved); there is no ``mix_stderr`` argument.  Expected message lines are
written out with positions counted by hand on the fixture files under tests/data/.
"""

from __future__ import annotations

import json
import math
import re
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner, Result

from idapbc_cli.cli import app
from idapbc_cli.model.spec import KEYS

DATA = Path(__file__).parent / "data"
CHECKS = DATA / "checks"
TOY = DATA / "toy.yaml"
ROOT = Path(__file__).parent.parent
SCHEMA = "idapbc.validate/1"
ISSUE_IDS = [
    "dimensions", "symmetry", "M_pd", "Md_pd", "G_rank", "G_perp", "equilibrium", "pde",
    "invariant_gradient",
]  # fmt: skip
VALID_KEYS = ", ".join(KEYS)  # test_spec checks them against issue 2


def invoke(*args: str | Path, env: dict[str, str] | None = None) -> Result:
    result = CliRunner().invoke(app, [str(a) for a in args], env=env)
    # Only typer.Exit / SystemExit may end a command: anything else would be a traceback.
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(
        result.exception
    )
    assert "Traceback" not in result.output
    return result


def stderr_lines(result: Result) -> list[str]:
    return [line for line in result.stderr.splitlines() if line.strip()]


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def toy_variant(tmp_path: Path, old: str, new: str, name: str = "variant.yaml") -> Path:
    text = TOY.read_text()
    assert old in text, old
    return write(tmp_path, name, text.replace(old, new, 1))


# ----------------------------------------------------------------------------- version and help


def test_version() -> None:
    r = invoke("--version")
    assert r.exit_code == 0
    assert r.stdout == f"idapbc {version('idapbc')}\n"


@pytest.mark.parametrize("command", ["validate", "check", "classify"])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_on_each_command(command: str, flag: str) -> None:
    r = invoke(command, flag)
    assert r.exit_code == 0
    assert "Usage" in r.stdout and command in r.stdout


def test_every_registered_command_has_help_text() -> None:
    commands = typer.main.get_command(app).commands  # type: ignore[attr-defined]
    assert {"validate", "check", "classify"} <= set(commands)
    for name, cmd in commands.items():
        assert (cmd.help or "").strip(), f"{name} has no help text"
        assert invoke(name, "--help").exit_code == 0
        for param in cmd.params:
            if param.name != "help" and getattr(param, "param_type_name", "") == "option":
                assert (param.help or "").strip(), f"{name} {param.opts} has no help text"


def test_top_level_help() -> None:
    r = invoke("--help")
    assert r.exit_code == 0
    for command in ("validate", "check", "classify"):
        assert command in r.stdout


def test_validate_help_mentions_its_options() -> None:
    r = invoke("validate", "--help")
    assert "--json" in r.stdout and "--set" in r.stdout


def test_validate_without_files_is_a_usage_error() -> None:
    assert invoke("validate").exit_code == 2


# --------------------------------------------------------------------- text output and exit codes


def test_valid_file_passes_with_exit_0() -> None:
    r = invoke("validate", TOY)
    assert r.exit_code == 0
    assert r.stderr == ""
    assert "toy" in r.stdout
    for cid in ISSUE_IDS:
        assert cid in r.stdout
    assert "\x1b[" not in r.stdout  # not a terminal: no colour codes


def test_no_color_is_honoured() -> None:
    r = invoke("validate", TOY, env={"NO_COLOR": "1"})
    assert r.exit_code == 0 and "\x1b[" not in r.stdout


def test_failing_check_exits_1_and_shows_the_reason() -> None:
    r = invoke("validate", CHECKS / "Md_pd_bad.yaml")
    assert r.exit_code == 1
    assert "Md_pd" in r.stdout
    assert "M_d is not positive definite at q_d: eigenvalues" in r.stdout


def test_undecided_check_exits_3(tmp_path: Path) -> None:
    r = invoke("validate", toy_variant(tmp_path, "  a: 2\n", "  a: null\n"))
    assert r.exit_code == 3


def test_undecided_run_does_not_claim_that_all_checks_pass(tmp_path: Path) -> None:
    r = invoke("validate", toy_variant(tmp_path, "  a: 2\n", "  a: null\n"))
    assert "all model checks pass" not in r.stdout


def test_missing_file_exits_2(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    r = invoke("validate", path)
    assert r.exit_code == 2
    assert stderr_lines(r) == [f"{path}:1:1: cannot read file: No such file or directory"]


@pytest.mark.parametrize(
    ("files", "code"),
    [
        ([TOY, CHECKS / "pde_bad.yaml"], 1),
        ([CHECKS / "pde_bad.yaml", DATA / "several_mistakes.yaml"], 2),
        ([DATA / "several_mistakes.yaml", TOY], 2),
    ],
)
def test_several_files_exit_with_the_worst_code(files: list[Path], code: int) -> None:
    assert invoke("validate", *files).exit_code == code


def test_several_files_undecided_and_fail(tmp_path: Path) -> None:
    undecided = toy_variant(tmp_path, "  a: 2\n", "  a: null\n")
    assert invoke("validate", TOY, undecided).exit_code == 3
    assert invoke("validate", undecided, CHECKS / "pde_bad.yaml").exit_code == 1


# ----------------------------------------------------------------------------- several mistakes


def test_several_mistakes_are_each_printed_with_line_and_column() -> None:
    f = DATA / "several_mistakes.yaml"
    r = invoke("validate", f)
    assert r.exit_code == 2
    assert r.stdout == ""
    expected = [
        f"{f}:2:23: coordinate 'q1' is listed twice",
        f"{f}:4:6: parameters 'g': found boolean-like 'yes' where a number or expression belongs"
        " (YAML 1.1 reads it as a boolean); quote it if it is a name",
        f"{f}:5:6: parameters 'a': scientific notation '1e-6' is not accepted (YAML 1.1 reads it"
        ' inconsistently); write a decimal such as 0.000001 or a fraction such as "1/1000000"',
        f"{f}:6:6: parameters 'c': '1:30' is a YAML 1.1 base-60 number; quote it or write a"
        " decimal",
        f"{f}:11:1: unknown key 'Mass' (valid keys: {VALID_KEYS})",
        f"{f}:13:25: invariants[1]: unknown key 'gian'; did you mean 'gain'? (valid keys: expr,"
        " gain)",
        f"{f}:15:12: gains 'k': '0x10' is an octal, hexadecimal, binary or underscored number in"
        " YAML 1.1; write a plain decimal",
    ]
    assert sorted(stderr_lines(r)) == sorted(expected)


def test_several_expression_mistakes_are_each_printed_with_line_and_column() -> None:
    f = DATA / "expression_mistakes.yaml"
    r = invoke("validate", f)
    assert r.exit_code == 2
    lines = stderr_lines(r)
    # exact lines where the message is the loader's or the model's own
    assert f"{f}:5:3: parameters form a cycle: a -> b -> a" in lines
    assert f"{f}:13:22: equilibrium: 'q3' is not a coordinate (coordinates: q1, q2)" in lines
    assert f"{f}:14:9: gains: 'kk' is not the gain of any invariant (gains: k)" in lines
    # columns inside expressions: the name (or operator) the parser complains about
    starts = {
        f"{f}:8:17: V: unknown name 'foo'",  # 'V: "g*cos(q2) + foo"'
        f"{f}:10:22: Md[2,2]: ",  # '[1, "q1 ^ 2"]': the ^
        f"{f}:12:20: invariants[1].expr: unknown name 'p1'",  # momenta only in J2
        f"{f}:15:8: Kv[1,1]: unknown name 'q1'",  # Kv is constant
    }
    for start in starts:
        assert any(line.startswith(start) for line in lines), (start, lines)
    assert len(lines) == 7
    hat = next(line for line in lines if line.startswith(f"{f}:10:22:"))
    assert "**" in hat  # the hint to write ** for powers


def test_mistakes_of_both_layers_are_reported_together(tmp_path: Path) -> None:
    path = toy_variant(tmp_path, 'V: "g*cos(q2)"', 'V: "g*cos(q2) + foo"\nMass: 3')
    lines = stderr_lines(invoke("validate", path))
    assert any(":14:17: V: unknown name 'foo'" in line for line in lines)
    assert any(":15:1: unknown key 'Mass'" in line for line in lines)


# ----------------------------------------------------------------------------- --json


def test_json_for_a_valid_file() -> None:
    r = invoke("validate", "--json", TOY)
    assert r.exit_code == 0
    doc = json.loads(r.stdout)
    assert doc["schema"] == SCHEMA
    assert doc["system"] == "toy"
    assert [c["id"] for c in doc["checks"]][: len(ISSUE_IDS)] == ISSUE_IDS
    for c in doc["checks"]:
        assert {"id", "ok", "detail"} <= set(c)
        assert isinstance(c["detail"], str) and c["detail"]
    assert all(c["ok"] is True for c in doc["checks"] if c["id"] in ISSUE_IDS)


def test_json_for_a_failing_file() -> None:
    r = invoke("validate", "--json", CHECKS / "M_pd_bad.yaml")
    assert r.exit_code == 1
    doc = json.loads(r.stdout)
    (m_pd,) = [c for c in doc["checks"] if c["id"] == "M_pd"]
    assert m_pd["ok"] is False
    assert m_pd["detail"].startswith("M is not positive definite at q_d: eigenvalues")
    others = [c for c in doc["checks"] if c["id"] in ISSUE_IDS and c["id"] != "M_pd"]
    assert all(c["ok"] is True for c in others)


def test_json_for_a_file_that_cannot_be_read_as_a_system() -> None:
    f = DATA / "several_mistakes.yaml"
    r = invoke("validate", "--json", f)
    assert r.exit_code == 2
    doc = json.loads(r.stdout)  # stdout holds the JSON only
    assert doc["schema"] == SCHEMA
    assert "checks" not in doc
    errors = doc["errors"]
    assert len(errors) == 7
    for e in errors:
        assert {"file", "line", "col", "message"} <= set(e)
        assert e["file"] == str(f)
    where = sorted((e["line"], e["col"]) for e in errors)
    assert where == [(2, 23), (4, 6), (5, 6), (6, 6), (11, 1), (13, 25), (15, 12)]
    (mass,) = [e for e in errors if e["line"] == 11]
    assert mass["message"] == f"unknown key 'Mass' (valid keys: {VALID_KEYS})"


def test_json_for_a_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    r = invoke("validate", "--json", path)
    assert r.exit_code == 2
    doc = json.loads(r.stdout)
    assert doc["schema"] == SCHEMA
    assert doc["errors"] == [
        {
            "file": str(path),
            "line": 1,
            "col": 1,
            "message": "cannot read file: No such file or directory",
        }
    ]


def test_json_for_several_files_is_a_list() -> None:
    r = invoke("validate", "--json", TOY, DATA / "several_mistakes.yaml")
    assert r.exit_code == 2
    docs = json.loads(r.stdout)
    assert isinstance(docs, list) and len(docs) == 2
    assert docs[0]["system"] == "toy" and "checks" in docs[0]
    assert "errors" in docs[1]
    assert all(d["schema"] == SCHEMA for d in docs)


# ----------------------------------------------------------------------------- --set


def eigenvalues_in(detail: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", detail.split("eigenvalues", 1)[1])]


def test_set_overrides_a_parameter() -> None:
    r = invoke("validate", "--json", "--set", "a=3", TOY)
    doc = json.loads(r.stdout)
    checks = {c["id"]: c for c in doc["checks"]}
    # a = 3 and c = a + 1 = 4: M_d = [[3, 1], [1, 4]], and (6) now needs z = 4*q1 - q2
    expected = sorted(np.linalg.eigvalsh(np.array([[3.0, 1.0], [1.0, 4.0]])))
    found = eigenvalues_in(checks["Md_pd"]["detail"])
    assert found == pytest.approx(expected, rel=1e-3)
    assert checks["pde"]["ok"] is False
    assert r.exit_code == 1


def test_set_can_be_repeated() -> None:
    r = invoke("validate", "--json", "--set", "a=3", "--set", "c=4", TOY)
    checks = {c["id"]: c for c in json.loads(r.stdout)["checks"]}
    assert eigenvalues_in(checks["Md_pd"]["detail"]) == pytest.approx(
        [(7 - math.sqrt(5)) / 2, (7 + math.sqrt(5)) / 2], rel=1e-3
    )


def test_set_to_null_makes_the_result_undecided() -> None:
    assert invoke("validate", "--set", "a=null", TOY).exit_code == 3


@pytest.mark.parametrize(
    ("arg", "expected"),
    [
        ("zz=1", "--set zz: unknown parameter 'zz' (parameters: g, a, c)"),
        ("a", "--set 'a': expected NAME=VALUE"),
        ("=3", "--set '=3': expected NAME=VALUE"),
    ],
)
def test_bad_set_is_a_usage_error(arg: str, expected: str) -> None:
    r = invoke("validate", "--set", arg, TOY)
    assert r.exit_code == 2
    assert stderr_lines(r) == [expected]


def test_set_value_is_parsed_safely(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    r = invoke("validate", "--set", f"a=__import__('os').system('touch {marker}')", TOY)
    assert r.exit_code == 2
    assert not marker.exists()


def test_error_in_a_set_value_names_the_option() -> None:
    r = invoke("validate", "--set", "a=yes", TOY)
    assert r.exit_code == 2
    # <--set NAME>:1:COL, COL inside the value (yes starts it)
    assert stderr_lines(r) == ["<--set a>:1:1: parameter 'a': unknown name 'yes'; declared names: g, a, c"]


def test_error_inside_a_set_value_gives_the_column_in_the_value() -> None:
    r = invoke("validate", "--set", "a=2 + bogus", TOY)
    assert r.exit_code == 2
    (line,) = stderr_lines(r)
    assert line.startswith("<--set a>:1:5: parameter 'a': unknown name 'bogus'")


def test_set_value_that_makes_a_parameter_infinite_is_an_error_at_the_parameter() -> None:
    path = ROOT / "systems" / "inertia_wheel.yaml"
    r = invoke("validate", "--set", "a2=-1", path)  # a1 = 1: gam1 = .../(a1 + a2)
    assert r.exit_code == 2
    (line,) = stderr_lines(r)
    assert line.startswith(f"{path}:")
    assert line.endswith(": parameter 'gam1' is not finite: division by zero (with --set a2=-1)")


# L free: M_pd is undecided (exit 3).  kap free: grad z(q_d) = (-kap, 1) is nonzero whatever kap
# is, so every check is decided and only kinetic_pde is skipped (exit 0).
@pytest.mark.parametrize(("name", "code"), [("L", 3), ("kap", 0)])
def test_ball_beam_with_a_free_parameter_validates_without_a_crash(name: str, code: int) -> None:
    r = invoke("validate", "--set", f"{name}=null", ROOT / "systems" / "ball_beam.yaml")
    assert r.exit_code == code  # none failed


# ----------------------------------------------------------------------------- injection


def with_marker(tmp_path: Path, fixture: str) -> tuple[Path, Path]:
    marker = tmp_path / "pwned"
    text = (DATA / fixture).read_text().replace("MARKER", str(marker))
    return write(tmp_path, fixture, text), marker


def test_injection_in_an_expression_is_rejected_without_running(tmp_path: Path) -> None:
    path, marker = with_marker(tmp_path, "injection.yaml")
    r = invoke("validate", path)
    assert r.exit_code == 2
    assert not marker.exists()
    (line,) = stderr_lines(r)
    # 'V: "__import__(...' on line 5: the text starts at column 5
    assert line.startswith(f"{path}:5:5: V: ")
    assert "not allowed" in line or "unknown function" in line


def test_python_tag_gadget_is_rejected_without_running(tmp_path: Path) -> None:
    path, marker = with_marker(tmp_path, "python_tag.yaml")
    r = invoke("validate", "--json", path)
    assert r.exit_code == 2
    assert not marker.exists()
    errors = json.loads(r.stdout)["errors"]
    assert {
        "file": str(path),
        "line": 5,
        "col": 4,
        "message": "YAML tag 'tag:yaml.org,2002:python/object/apply:os.system' is not allowed"
        " in a system file",
    } in errors


ATTACKS = [
    "__import__('os').system('touch MARKER')",
    "exec(\"open('MARKER', 'w')\")",
    "eval(\"__import__('os').system('touch MARKER')\")",
    "(lambda: __import__('os').system('touch MARKER'))()",
    "q1.__class__.__mro__[1].__subclasses__()",
    "open('MARKER', 'w')",
    "[c for c in ().__class__.__base__.__subclasses__()]",
    'f\'{__import__("os").system("touch MARKER")}\'',
]
# (line in toy.yaml, replacement, line and column where the quoted text starts)
PLACES = [
    ("M: [[1, 0], [0, 1]]", "M: [[1, 0], [0, {}]]", 13, 18),
    ('  g: "981/100"', "  g: {}", 10, 7),
    ('  - {expr: "3*q1 - q2", gain: k}', "  - {{expr: {}, gain: k}}", 18, 13),
    ("equilibrium: {q1: 0, q2: 0}", "equilibrium: {{q1: 0, q2: {}}}", 19, 27),
    ("gains: {k: 5}", "gains: {{k: {}}}", 20, 13),
]


@pytest.mark.parametrize("attack", ATTACKS)
@pytest.mark.parametrize(("old", "template", "line", "col"), PLACES)
def test_injection_anywhere_is_rejected_without_running(
    tmp_path: Path, attack: str, old: str, template: str, line: int, col: int
) -> None:
    marker = tmp_path / "pwned"
    quoted = json.dumps(attack.replace("MARKER", str(marker)))  # a valid YAML double-quoted scalar
    path = toy_variant(tmp_path, old, template.format(quoted))
    r = invoke("validate", "--json", path)
    assert r.exit_code == 2, r.stdout
    assert not marker.exists()
    errors = json.loads(r.stdout)["errors"]
    assert errors
    first = errors[0]
    # located at the construct: the start of the text, or of the lambda inside '(...)'
    assert (first["line"], first["col"]) == (line, col + attack.startswith("("))
    assert "is not allowed" in first["message"] or "unknown function" in first["message"]


# ----------------------------------------------------------------------------- crashes


def test_singular_model_at_q_d_does_not_crash_the_cli(tmp_path: Path) -> None:
    path = toy_variant(tmp_path, "M: [[1, 0], [0, 1]]", 'M: [["1/q1", 0], [0, 1]]')
    r = CliRunner().invoke(app, ["validate", str(path)])
    assert r.exception is None or isinstance(r.exception, SystemExit)
    assert r.exit_code == 1
    assert "M[1,1] is not defined at q_d (division by zero)" in r.stdout


@pytest.mark.parametrize(
    ("old", "new", "detail"),
    [
        ('V: "g*cos(q2)"', 'V: "sqrt(q2 - 1)"', "V is not real at q_d (square root of a negative number)"),
        ('"3*q1 - q2"', '"log(q1)"', "z is not defined at q_d (log(0))"),
    ],
)
def test_values_undefined_at_q_d_fail_validate_and_check(
    tmp_path: Path, old: str, new: str, detail: str
) -> None:
    path = toy_variant(tmp_path, old, new)
    r = invoke("validate", "--json", path)
    assert r.exit_code == 1
    doc = json.loads(r.stdout)
    assert any(c["ok"] is False and c["detail"].endswith(detail) for c in doc["checks"])
    assert invoke("check", path).exit_code == 1
