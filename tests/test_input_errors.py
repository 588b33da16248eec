"""Input errors that used to be internal errors (exit 4), or errors without a location (issue 23).

Each test is one class, fixed at its root: text that no UTF-8 output can hold (a lone
surrogate in the file, a file name that is not UTF-8), an explicit ``correction:`` C
that is not an m x n real matrix, and the files rewritten in part (``table --update``,
``invariants -o``), which keep every byte outside the part they replace, line endings
included.  The expected lines are written out by hand from the inputs.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from idapbc_cli.cli import app
from idapbc_cli.output.render import TABLE_BEGIN, TABLE_END

ROOT = Path(__file__).resolve().parents[1]
PENDUBOT = ROOT / "systems" / "pendubot.yaml"
TOY = ROOT / "tests" / "data" / "toy.yaml"
runner = CliRunner()

COMMANDS = [["check"], ["validate"], ["controller", "--lang", "c"], ["simulate"], ["report", "--no-plots"]]


def _invoke(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


def _line_of(text: str, needle: str) -> tuple[int, int]:
    """1-based line and column of the first ``needle`` in ``text`` (a hand locator)."""
    i = text.index(needle)
    return text[:i].count("\n") + 1, i - (text.rfind("\n", 0, i) + 1) + 1


# ---------------------------------------------------------------------------- lone surrogates


@pytest.mark.parametrize("cmd", [*COMMANDS, ["check", "--junit", "JUNIT"]])
def test_a_lone_surrogate_in_the_name_is_a_located_input_error(tmp_path: Path, cmd: list[str]) -> None:
    text = PENDUBOT.read_text().replace("name: pendubot", 'name: "pend\\ud800ubot"')
    f = tmp_path / "s.yaml"
    f.write_text(text)
    args = [a.replace("JUNIT", str(tmp_path / "j.xml")) for a in cmd]
    r = _invoke(*args, f)
    assert r.exit_code == 2, r.output
    line, col = _line_of(text, '"pend')
    assert r.stderr.splitlines()[0] == f"{f}:{line}:{col}: the text holds the lone surrogate \\ud800, which is not a character"


# ---------------------------------------------------------------------------- file names that are not UTF-8


@pytest.mark.skipif(os.name != "posix", reason="POSIX file names are bytes")
def test_a_file_name_that_is_not_utf8_is_shown_escaped(tmp_path: Path) -> None:
    name = os.fsdecode(b"p\xff.yaml")  # 'p\udcff.yaml', as Python gets it from the command line
    f = tmp_path / name
    f.write_bytes(PENDUBOT.read_bytes())
    shown = str(tmp_path / "p\\xff.yaml")
    junit = tmp_path / "j.xml"
    r = _invoke("check", f, "--junit", junit)
    assert r.exit_code == 1, r.output  # the Pendubot's paper design fails (unstable linearization)
    assert f'name="{shown}"' in junit.read_text(encoding="utf-8")
    r = _invoke("validate", f, "--junit", junit)  # the validate suite names its cases by the argument
    assert r.exit_code == 0, r.output
    assert f'name="{shown}"' in junit.read_text(encoding="utf-8")
    r = _invoke("sweep", f, "--grid", "k=1000:2000:2", "--spot-checks", "0", "-o", tmp_path / os.fsdecode(b"o\xff\n.csv"))
    assert r.exit_code == 0, r.output
    assert r.stderr.splitlines()[-1] == f"wrote {tmp_path}/o\\xff\\x0a.csv"
    summary = tmp_path / "summary.md"
    r = runner.invoke(app, ["report", str(f), "--github", "--no-plots"], env={"GITHUB_STEP_SUMMARY": str(summary)})
    assert r.exit_code == 1, r.output
    assert f"`{shown}`" in summary.read_text(encoding="utf-8")
    out = tmp_path / os.fsdecode(b"r\xfe.md")
    r = _invoke("report", f, "--no-plots", "-o", out)
    assert r.exit_code == 1 and f"`{shown}`" in out.read_text(encoding="utf-8"), r.output


# ---------------------------------------------------------------------------- correction: C


def _with_correction(tmp: Path, value: str) -> tuple[Path, str]:
    text = PENDUBOT.read_text() + f"correction: {value}\n"
    f = tmp / "c.yaml"
    f.write_text(text)
    return f, text


@pytest.mark.parametrize("cmd", COMMANDS[:4])
@pytest.mark.parametrize(
    ("entry", "value"),
    [("sqrt(-1)", "1.0*I"), ("log(-1)", "3.14159*I"), ("asin(2)", "1.5708 - 1.31696*I")],
)
def test_a_complex_entry_of_C_is_a_located_input_error(tmp_path: Path, cmd: list[str], entry: str, value: str) -> None:
    f, text = _with_correction(tmp_path, f'[["{entry}", 0]]')
    r = _invoke(*cmd, f)
    assert r.exit_code == 2, r.output
    line, col = _line_of(text, f'"{entry}"')
    assert r.stderr.splitlines()[0] == f"{f}:{line}:{col}: correction[1,1]: {entry} = {value} is not a finite real number"


@pytest.mark.parametrize("cmd", COMMANDS[:4])
@pytest.mark.parametrize(("C", "shape"), [("[[1, 2, 3]]", "1 x 3"), ("[[1], [2]]", "2 x 1")])
def test_a_C_of_the_wrong_shape_is_a_located_input_error_in_every_command(
    tmp_path: Path, cmd: list[str], C: str, shape: str
) -> None:
    # The Pendubot has n = 2 coordinates and m = 1 input: C is 1 x 2.
    f, text = _with_correction(tmp_path, C)
    r = _invoke(*cmd, f)
    assert r.exit_code == 2, r.output
    line, col = _line_of(text, f"correction: {C}")
    assert r.stderr.splitlines()[0] == (
        f"{f}:{line}:{col + len('correction: ')}: correction: C must be 1 x 2 (one row per input, one column per"
        f" coordinate), got {shape}; write it as a list of rows, e.g. [[...]]"
    )


# ---------------------------------------------------------------------------- table --update


def test_table_update_with_the_end_marker_first_is_a_located_input_error(tmp_path: Path) -> None:
    doc = tmp_path / "t.md"
    doc.write_text(f"intro\n{TABLE_END}\nold\n{TABLE_BEGIN}\nafter\n")
    r = _invoke("table", TOY, "--update", doc)
    assert r.exit_code == 2, r.output
    assert r.stderr.splitlines()[0] == f"{doc}:2:1: the end marker comes before the begin marker {TABLE_BEGIN}"


@pytest.mark.parametrize("eol", ["\r\n", "\r"])
def test_table_update_keeps_the_line_endings_and_every_byte_outside_the_table(tmp_path: Path, eol: str) -> None:
    doc = tmp_path / "t.md"
    head, tail = f"intro{eol}  keep  {eol}", f"after{eol}last line without an end"
    doc.write_bytes(f"{head}{TABLE_BEGIN}{eol}old{eol}{TABLE_END}{tail}".encode())
    r = _invoke("table", TOY, "--update", doc)
    assert r.exit_code == 0, r.output
    new = doc.read_bytes().decode()
    assert new.startswith(head + TABLE_BEGIN + eol) and new.endswith(TABLE_END + tail)
    table = new[len(head + TABLE_BEGIN + eol) : -len(TABLE_END + tail)]
    assert "| [toy](toy.yaml) |" in table
    other = "\n" if eol != "\n" else "\r"
    assert other not in table.replace(eol, "")  # no LF left inside the CRLF / CR table
    assert table.endswith(eol) and table.count(eol) >= 3  # header, rule, one row


# ---------------------------------------------------------------------------- invariants -o


@pytest.mark.parametrize("eol", ["\r\n", "\r"])
def test_invariants_output_keeps_the_line_endings(tmp_path: Path, eol: str) -> None:
    lines = TOY.read_text().splitlines()
    src = tmp_path / "toy.yaml"
    src.write_bytes(eol.join(lines).encode() + eol.encode())
    new = tmp_path / "new.yaml"
    r = _invoke("invariants", src, "-o", new)
    assert r.exit_code == 0, r.output
    got = new.read_bytes().decode()
    got_lines = got.split(eol)
    assert got.endswith(eol) and ("\n" not in got.replace(eol, "") if eol == "\r" else "\r" not in got.replace(eol, ""))
    k = lines.index("invariants:")
    # every line but the invariant's stays as it was, byte for byte, with its own ending
    assert got_lines[: k + 1] == lines[: k + 1] and got_lines[k + 2 : -1] == lines[k + 2 :]
    assert re.fullmatch(r'  - \{expr: ".*", gain: k\}', got_lines[k + 1])


def test_invariants_output_of_a_flow_mapping_file_is_located(tmp_path: Path) -> None:
    src = tmp_path / "flow.yaml"
    import json

    import yaml

    src.write_text("# one flow mapping\n" + json.dumps(yaml.safe_load(TOY.read_text())) + "\n")
    r = _invoke("invariants", src, "-o", tmp_path / "new.yaml")
    assert r.exit_code == 2, r.output
    assert r.stderr.splitlines()[0] == f"{src}:2:1: cannot fill in invariants: the top level is not a block mapping (key: value lines)"
    assert not (tmp_path / "new.yaml").exists()


def test_invariants_output_with_set_is_refused(tmp_path: Path) -> None:
    # toy.yaml says a: 2; invariants for a = 3 (z = 4 q1 - q2) written into it would fail
    # its pde check, so the file is not written.
    new = tmp_path / "new.yaml"
    r = _invoke("invariants", TOY, "--set", "a=3", "-o", new)
    assert r.exit_code == 2, r.output
    assert r.stderr.splitlines()[0] == (
        f"-o with --set: the invariants would be derived for a = 3, but {new} would keep the values of {TOY};"
        " change the parameters in the file and run invariants -o without --set (--set NAME=null, which keeps"
        " NAME a symbol, is fine)"
    )
    assert not new.exists()
    r = _invoke("invariants", TOY, "--set", "a=3")  # without -o it derives them as asked
    assert r.exit_code == 0, r.output


# ---------------------------------------------------------------------------- one limit for Kv

KV_MATRIX = ROOT / "tests" / "data" / "kv_matrix.yaml"


@pytest.mark.parametrize("cmd", [["check"], ["controller", "--allow-fail"], ["simulate"]])
def test_a_file_kv_beyond_the_gains_limit_is_a_located_error(tmp_path: Path, cmd: list[str]) -> None:
    """A file's Kv has the limit of ``--kv`` and of the gains (1e12), not the 1e100 of
    other values: Kv is a gain of the law (README, gains.damping_option)."""
    text = KV_MATRIX.read_text().replace("  kv: 2", '  kv: "10**12 + 1"')
    f = tmp_path / "kv.yaml"
    f.write_text(text)
    line, col = _line_of(text, '"kv", "1/2"')
    r = _invoke(*cmd, f)
    assert r.exit_code == 2, r.output
    assert r.stderr.splitlines() == [
        f"{f}:{line}:{col}: Kv[1,1]: 1000000000001 is out of range (the limit is 1e+12, as for the gains)"
    ]


def test_a_file_kv_far_beyond_the_limit_is_shown_short(tmp_path: Path) -> None:
    """10^64 (65 digits) is named as 1e+64 at its located key, as --kv names its values."""
    text = KV_MATRIX.read_text().replace("  kv: 2", '  kv: "10**64"')
    f = tmp_path / "kv.yaml"
    f.write_text(text)
    line, col = _line_of(text, '"kv", "1/2"')
    r = _invoke("check", f)
    assert (r.exit_code, r.stderr.splitlines()) == (
        2, [f"{f}:{line}:{col}: Kv[1,1]: 1e+64 is out of range (the limit is 1e+12, as for the gains)"]
    )


def test_kv_at_the_limit_is_accepted_and_the_option_has_the_same_limit(tmp_path: Path) -> None:
    import idapbc_cli as ip
    from idapbc_cli.analysis.check import load_system
    from idapbc_cli.base.errors import IdapbcError

    f = tmp_path / "kv.yaml"
    f.write_text(KV_MATRIX.read_text().replace("  kv: 2", '  kv: "10**12"'))
    assert float(load_system(f).kv_floats()[0, 0]) == 1e12
    r = _invoke("controller", PENDUBOT, "--kv", "1.000001e12")
    assert (r.exit_code, r.stderr.splitlines()) == (
        2, ["--kv: Kv entry 1.000001e+12 is out of range (the limit is 1e+12, as for the gains)"]
    )
    import sympy as sp

    q1, q2 = sp.symbols("q1 q2")
    with pytest.raises(IdapbcError, match=r"Kv\[1,1\]: 1000000000001 is out of range \(the limit is 1e\+12, as for the gains\)"):
        ip.System.from_sympy(
            [q1, q2], sp.eye(2), sp.cos(q2), sp.Matrix([[1], [0]]), Md=sp.Matrix([[2, 1], [1, 3]]),
            invariants=[(3 * q1 - q2, "k")], gains={"k": 5}, Kv=sp.Matrix([[10**12 + 1]]), name="toy",
        )


@pytest.mark.parametrize(
    ("kv", "shown"),
    [
        # 10^999, -10^999 and 10^5000 by hand: one significant figure, the exponent in full
        ("1e999", "1e+999"),
        ("-1e999", "-1e+999"),
        ("1e5000", "1e+5000"),  # beyond Python's 4300-digit int-to-text limit: was an internal error (exit 4)
        # 123456789012345678 x 10^990 = 1.23456789012345678e+1007, rounded to 12 significant figures
        ("123456789012345678e990", "1.23456789012e+1007"),
        # e^1000 = 1.97007111401704699...e434 (decimal.Decimal(1000).exp()): was shown as "inf"
        ("exp(1000)", "1.97007111402e+434"),
    ],
)
def test_a_kv_beyond_float64_is_shown_short_in_its_error(kv: str, shown: str) -> None:
    """An exact --kv entry beyond a double is named in at most 12 significant figures, not by its
    hundreds of digits (issue: ``check --kv 1e999`` printed all 1000)."""
    r = _invoke("check", PENDUBOT, "--kv", kv)
    assert (r.exit_code, r.stderr.splitlines()) == (2, [f"--kv: Kv entries must be finite real numbers, found {shown}"])


# ---------------------------------------------------------------------------- no traceback at exit


def test_table_of_a_missing_file_exits_2_without_a_traceback(tmp_path: Path) -> None:
    """table stopped reading its files' outcomes at the first input error and left the
    worker's generator to the interpreter's shutdown, which printed "Exception ignored
    ... OSError: [Errno 9] Bad file descriptor" with a traceback after the located error."""
    import subprocess
    import sys

    missing = tmp_path / "missing.yaml"
    r = subprocess.run(
        [sys.executable, "-c", "from idapbc_cli.cli import main; main()", "table", str(missing), str(TOY)],
        capture_output=True, text=True, timeout=600, check=False,
    )
    assert r.returncode == 2
    assert r.stderr.splitlines() == [f"{missing}:1:1: cannot read file: No such file or directory"]
