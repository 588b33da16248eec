"""Generated code stays code: hostile names, paths and numbers, and where ``controller`` writes.

Issue 23: names and paths that reach the C, Python and LaTeX exports; the C
header beside a device; integer literals beyond 2^63 (C) and beyond the range of
a double (Python); option errors of ``controller``.  Each case is judged
independently of the exporter: by the YAML reader's verdict on the same name, by
the C compiler (``cc -Wall -Wextra -Werror``), by Python's own tokenizer and
importer, and by the plain numpy law of the test module of ``controller``.
"""

from __future__ import annotations

import ctypes
import dataclasses
import importlib.util
import io
import shutil
import subprocess
import tokenize
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import sympy as sp
from typer.testing import CliRunner, Result

from idapbc_cli.analysis.check import load_system
from idapbc_cli.analysis.simulate import compile_field
from idapbc_cli.base.errors import IdapbcError, SpecError, UsageError
from idapbc_cli.cli import app
from idapbc_cli.design.controller import ControllerCode, Lang, generate_controller
from idapbc_cli.model.system import System

ROOT = Path(__file__).resolve().parents[1]
WHEEL = ROOT / "systems" / "inertia_wheel.yaml"
CC = shutil.which("cc") or shutil.which("gcc")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror"]
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")

#: Names that must never reach generated code (issue 23's, and their kin).
HOSTILE = [
    "k */ int injected; /*",
    "x}\\input{/etc/passwd}\\iffalse{",
    "q1\nimport os",
    "a??/",
    "k1 ",
]


def invoke(*args: str | Path) -> Result:
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    return result


def _wheel(coord: str = "q1", gain: str = "k", param: str = "b", name: str = "wheel") -> System:
    """The inertia wheel of systems/ (numbers of the file) through System.from_sympy."""
    q1, q2, b = sp.Symbol(coord), sp.Symbol("q2"), sp.Symbol(param)
    return System.from_sympy(
        [q1, q2], sp.diag(1, sp.Rational(1, 10)), 10 * (sp.cos(q1) - 1) + 0 * b, sp.Matrix([[-1], [1]]),
        Md=sp.Matrix([[1, -2], [-2, 5]]), invariants=[(q2 + 30 * q1, gain)], params={b: 1}, name=name,
    )  # fmt: skip


def _yaml_refuses(tmp_path: Path, field: str, value: str) -> str:
    """The YAML reader's message for ``value`` as a coordinate, parameter or gain name."""
    text = WHEEL.read_text()
    quoted = '"' + value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if field == "coordinate":
        text = text.replace("coordinates: [q1, q2]", f"coordinates: [{quoted}, q2]")
    elif field == "gain":
        text = text.replace("gain: k}", f"gain: {quoted}}}")
    else:
        text = text.replace("parameters:\n", f"parameters:\n  {quoted}: 1\n")
    path = tmp_path / f"{field}.yaml"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        load_system(path)
    return str(info.value)


@pytest.mark.parametrize("field", ["coordinate", "gain", "parameter"])
@pytest.mark.parametrize("bad", HOSTILE, ids=range(len(HOSTILE)))
def test_from_sympy_refuses_every_name_the_yaml_reader_refuses(bad: str, field: str, tmp_path: Path) -> None:
    assert "expected a name" in _yaml_refuses(tmp_path, field, bad)
    kw = {"coordinate": "coord", "gain": "gain", "parameter": "param"}[field]
    with pytest.raises(IdapbcError, match="expected a name"):
        _wheel(**{kw: bad})


def test_from_sympy_refuses_reserved_names_as_the_yaml_reader_does(tmp_path: Path) -> None:
    for field, kw in (("coordinate", "coord"), ("gain", "gain"), ("parameter", "param")):
        message = _yaml_refuses(tmp_path, field, "lambda")
        assert "reserved" in message
        with pytest.raises(IdapbcError, match="'lambda' is reserved"):
            _wheel(**{kw: "lambda"})


@pytest.mark.parametrize("lang", list(Lang))
def test_the_exporter_refuses_a_hand_built_system_with_a_hostile_name(lang: Lang) -> None:
    s = _wheel()
    bad = sp.Symbol("x}\\input{/etc/passwd}\\iffalse{", real=True)
    hostile = dataclasses.replace(s, q=(bad, *s.q[1:]))
    with pytest.raises(UsageError, match="coordinate .*expected a name"):
        generate_controller(hostile, {"k": 5.0}, lang=lang)


#: System names that are text (not identifiers): every target language must keep them inert.
NAMES = [
    "a /* b */ c",
    "end */ int injected; /*",
    "trigraph ??/",
    "x??=y ???/",
    "bidi \u202e reversed \u2066",
    "line\nbreak\r\u2028\u2029\x85 sep",
    "tail\\",
    "coding: utf-7 +AAo-INJECTED = 1",
    "x}\\input{/etc/passwd}\\iffalse{",
    "**//**/*",
]


def _hostile_file(tmp_path: Path, name: str) -> Path:
    """The inertia wheel under a hostile system name, in a directory whose path has ``/*`` and ``??/``."""
    where = tmp_path / "d" / "*x??" / "y*"
    where.mkdir(parents=True)
    text = WHEEL.read_text().replace("name: inertia_wheel", "name: " + '"' + name.encode("unicode_escape").decode().replace('"', '\\"') + '"')
    path = where / "sys.yaml"
    path.write_text(text)
    assert load_system(path).name == name
    return path


def _compile(tmp: Path, code: ControllerCode) -> ctypes.CDLL:
    assert CC is not None and code.header is not None
    (tmp / "law.c").write_text(code.source)
    (tmp / "law.h").write_text(code.header)
    (tmp / "driver.c").write_text('#include "law.h"\n#include "law.c"\nint main(void) { return 0; }\n')
    res = subprocess.run([CC, *CFLAGS, "-fsyntax-only", "driver.c"], capture_output=True, text=True, cwd=tmp)
    assert res.returncode == 0, res.stderr
    res = subprocess.run([CC, *CFLAGS, "-O1", "-shared", "-fPIC", "-o", "law.so", "law.c", "-lm"], capture_output=True, text=True, cwd=tmp)
    assert res.returncode == 0, res.stderr
    lib = ctypes.CDLL(str(tmp / "law.so"))
    assert not hasattr(lib, "injected")
    return lib


def _import(tmp: Path, source: str, stem: str) -> ModuleType:
    path = tmp / f"{stem}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(stem, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@needs_cc
@pytest.mark.parametrize("name", NAMES, ids=range(len(NAMES)))
def test_hostile_system_names_and_paths_stay_inside_comments(name: str, tmp_path: Path) -> None:
    path = _hostile_file(tmp_path, name)
    s = load_system(path)
    c = generate_controller(s, {"k": 5.0}, lang=Lang.C, name="law")
    _compile(tmp_path, c)
    py = generate_controller(s, {"k": 5.0}, lang=Lang.PYTHON)
    # Python's own reading of the file: UTF-8, and the module does what the source says
    assert tokenize.detect_encoding(io.BytesIO(py.source.encode()).readline)[0] == "utf-8"
    mod = _import(tmp_path, py.source, "law_py")
    assert mod.SYSTEM == name and not hasattr(mod, "INJECTED")
    assert np.all(np.isfinite(mod.u([0.1, 0.2], [0.0, 0.1])))
    tex = generate_controller(s, {"k": 5.0}, lang=Lang.LATEX).source
    for line in tex.splitlines():  # everything before the align environment is comment
        if line == "\\begin{align}":
            break
        assert line.startswith("%"), line
    assert "\\input" not in tex.split("\\begin{align}")[1]


# ---------------------------------------------------------------------------
# Nothing is written beside a non-regular output, and a refusal writes nothing
# ---------------------------------------------------------------------------

CABLE = ROOT / "systems" / "cable_robot.yaml"  # passes at its file gains: no --allow-fail needed


def test_c_beside_a_device_is_refused_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "law.c"
    out.symlink_to("/dev/null")  # -o names a device (through a link, as /dev/stdout does)
    r = invoke("controller", CABLE, "--lang", "c", "-o", out)
    assert r.exit_code == 2
    assert r.stderr.startswith(f"-o {out}: not a regular file;") and "header" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["law.c"] and out.is_symlink()


def test_c_to_proc_self_fd_1_writes_nothing_and_exits_2() -> None:
    import os
    import sys

    env = dict(os.environ, NO_COLOR="1")
    res = subprocess.run(
        [sys.executable, "-c", "from idapbc_cli.cli import app; app(prog_name='idapbc')", "controller", str(CABLE), "--lang", "c", "-o", "/proc/self/fd/1"],
        capture_output=True, text=True, env=env, cwd=ROOT, check=False,
    )  # fmt: skip
    assert res.returncode == 2, res.stderr
    assert res.stdout == ""
    assert res.stderr.startswith("-o /proc/self/fd/1: not a regular file;")


def test_c_whose_header_is_not_a_regular_file_is_refused_before_writing(tmp_path: Path) -> None:
    out = tmp_path / "law.c"
    (tmp_path / "law.h").mkdir()
    r = invoke("controller", CABLE, "--lang", "c", "-o", out)
    assert r.exit_code == 2
    assert r.stderr.strip() == f"-o {out}: the header {tmp_path / 'law.h'} exists and is not a regular file"
    assert not out.exists()


def test_the_header_never_replaces_the_input_or_the_c_file(tmp_path: Path) -> None:
    given = tmp_path / "cable.h"  # a system file that happens to end in .h
    given.write_bytes(CABLE.read_bytes())
    r = invoke("controller", given, "--lang", "c", "-o", tmp_path / "cable.c")
    assert r.exit_code == 2 and "is the input" in r.stderr
    assert given.read_bytes() == CABLE.read_bytes() and not (tmp_path / "cable.c").exists()
    (tmp_path / "law.h").symlink_to("law.c")  # the header would land in the C file
    r = invoke("controller", CABLE, "--lang", "c", "-o", tmp_path / "law.c")
    assert r.exit_code == 2 and "is the C file itself" in r.stderr
    assert not (tmp_path / "law.c").exists()


# ---------------------------------------------------------------------------
# Numbers beyond 2^63 and beyond the range of a double
# ---------------------------------------------------------------------------


def _scaled_wheel(tmp_path: Path, eps: str, power: int) -> Path:
    """The inertia wheel with ``(q2/eps)**power`` added to V (a stiff spring on the disk)."""
    text = WHEEL.read_text()
    text = text.replace("  a3: 5 ", f'  eps: "{eps}"\n  a3: 5 ')
    text = text.replace('V: "m3*(cos(q1) - 1)"', f'V: "m3*(cos(q1) - 1) + (q2/eps)**{power}"')
    path = tmp_path / f"scaled_{power}.yaml"
    path.write_text(text)
    return path


@needs_cc
def test_a_coefficient_beyond_2_63_compiles_and_c_equals_python(tmp_path: Path) -> None:
    # eps = 1e-5: grad V has 4e20 q2^3, a 21-digit integer (more than any C integer type holds)
    s = load_system(_scaled_wheel(tmp_path, "1/100000", 4))
    assert 4 * sp.Integer(10) ** 20 in s.V.xreplace(s.param_values).diff(s.q[1]).atoms(sp.Integer)
    gains = {"k": 5.0}
    lib = _compile(tmp_path, generate_controller(s, gains, lang=Lang.C, name="law"))
    mod = _import(tmp_path, generate_controller(s, gains, lang=Lang.PYTHON).source, "scaled_py")
    field = compile_field(s, gains)
    rng = np.random.default_rng(7)
    D = ctypes.c_double
    for _ in range(50):
        q, p = rng.uniform(-0.2, 0.2, 2), rng.uniform(-0.2, 0.2, 2)
        out = (D * 1)()
        lib.law_u((D * 2)(*q), (D * 2)(*p), out)
        ref = field.evaluate(np.concatenate([q, p]))[1]  # simulate's law (lambdified sympy)
        assert np.max(np.abs(mod.u(q, p) - ref)) <= 1e-12 * np.max(np.abs(ref))
        assert abs(out[0] - ref[0]) <= 1e-12 * abs(ref[0])


def test_a_number_beyond_a_double_is_refused_located_by_export_and_simulate(tmp_path: Path) -> None:
    # eps = 1e-50: grad V has 8e400 q2^7; no double holds it
    path = _scaled_wheel(tmp_path, "1/10**50", 8)
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if t.startswith("V: "))
    for lang in ("python", "c", "latex"):
        out = tmp_path / f"law.{lang}"
        r = invoke("controller", path, "--gain", "k=5", "--allow-fail", "--lang", lang, "-o", out)
        assert r.exit_code == 2, r.output
        assert r.stderr.startswith(f"{path}:{line}:1: V: the control law's term grad V has the number 8.00e+400")
        assert not out.exists()
    r = invoke("simulate", path, "--gain", "k=5", "--t", "1")
    assert r.exit_code == 2 and r.stderr.startswith(f"{path}:{line}:1: V:")
    with pytest.raises(SpecError):
        generate_controller(load_system(path), {"k": 5.0})


def test_a_large_but_finite_coefficient_evaluates_in_python(tmp_path: Path) -> None:
    # eps = 1e-60: grad V has 5e300 q2^4, a double; u is a number, not an OverflowError
    s = load_system(_scaled_wheel(tmp_path, "1/10**60", 5))
    mod = _import(tmp_path, generate_controller(s, {"k": 5.0}, lang=Lang.PYTHON).source, "large_py")
    u = mod.u([0.0, 1e-80], [0.0, 0.0])
    ref = compile_field(s, {"k": 5.0}).evaluate(np.array([0.0, 1e-80, 0.0, 0.0]))[1]
    assert np.isfinite(u).all() and np.allclose(u, ref, rtol=1e-12)


# ---------------------------------------------------------------------------
# Option errors of controller name the option
# ---------------------------------------------------------------------------


def test_given_gains_export_a_model_fail_design_with_allow_fail(tmp_path: Path) -> None:
    # Kv = -1 fails the model check Kv_pd; the gains are given, so nothing asks for them
    path = tmp_path / "kv_negative.yaml"
    path.write_text(WHEEL.read_text() + "Kv: [[-1]]\n")
    out = tmp_path / "law.py"
    r = invoke("controller", path, "--gain", "k=5", "--allow-fail", "-o", out)
    assert r.exit_code == 0, r.output
    assert "give --gain" not in r.stderr and "although its verdict is fail" in r.stderr
    head = out.read_text()
    assert "# gains: k = 5.0" in head and "model check 'Kv_pd' failed" in head
    r = invoke("controller", path, "--gain", "k=5")  # without --allow-fail: refused as a fail
    assert r.exit_code == 1 and "refusing to export the law at k = 5" in r.stderr
    r = invoke("simulate", path, "--gain", "k=5", "--t", "0.1", "--json")  # the same gains rule
    assert r.exit_code == 0, r.output
    assert '"gains": {\n    "k": 5.0\n  }' in r.stdout or '"k": 5.0' in r.stdout


@pytest.mark.parametrize(
    ("kv", "message"),
    [
        # --kv is a matrix option since issue 19 (gains.damping_matrix): the messages say what Kv is
        ("1e308", "--kv: Kv entry 1e+308 is out of range (the limit is 1e+12, as for the gains)"),
        ("1e200", "--kv: Kv entry 1e+200 is out of range (the limit is 1e+12, as for the gains)"),
        ("-1", "--kv: Kv is not positive definite: eigenvalues -1, -1"),
        ("0", "--kv: Kv is not positive definite: eigenvalues 0, 0"),
        ("inf", "--kv: expected finite numbers, found inf"),
    ],
)
@pytest.mark.parametrize("command", ["controller", "simulate"])
def test_kv_out_of_range_is_an_error_naming_kv(command: str, kv: str, message: str, tmp_path: Path) -> None:
    out = tmp_path / "law.py"
    extra = ["-o", str(out)] if command == "controller" else ["--t", "1"]
    r = invoke(command, CABLE, f"--kv={kv}", *extra)
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [message]
    assert not out.exists()


def test_kv_of_the_api_is_range_checked_as_the_option() -> None:
    s = load_system(CABLE)
    with pytest.raises(UsageError, match=r"^Kv: an entry is out of range \(the limit is 1e\+12"):
        generate_controller(s, {"k1": 10.0, "k2": 10.0}, Kv=1e200 * np.eye(2))


@pytest.mark.parametrize("command", ["controller", "simulate"])
def test_correct_on_a_design_failing_its_model_checks_is_refused_not_a_crash(command: str, tmp_path: Path) -> None:
    # abs(q1) at q_d = 0: V has no Hessian there (check's model check 'equilibrium'); C is built from it
    # (found by the controller fuzz campaign: an internal error before)
    path = tmp_path / "kink.yaml"
    path.write_text(WHEEL.read_text().replace('V: "m3*(cos(q1) - 1)"', 'V: "m3*(cos(q1) - 1) + abs(q1)"'))
    extra = ["--allow-fail"] if command == "controller" else ["--t", "1"]
    r = invoke(command, path, "--gain", "k=5", "--correct", *extra)
    assert r.exit_code == 2
    assert r.stderr.startswith(f"{path}: cannot correct: model check 'equilibrium' failed: V is not twice differentiable")
    assert invoke("check", path, "--correct").exit_code == 1  # check's verdict on the same file: fail


@pytest.mark.parametrize("command", ["check", "controller", "simulate"])
def test_a_bad_gain_expression_is_located_in_the_option(command: str) -> None:
    # as --set is: <--gain NAME>:1:COL, COL the column inside the value (found by the fuzz campaign)
    r = invoke(command, WHEEL, "--gain", "k=2*foo")
    assert r.exit_code == 2
    assert r.stderr.splitlines()[0].startswith("<--gain k>:1:3: gain 'k': unknown name 'foo'")
    r = invoke(command, WHEEL, "--gain", "k=1e12")
    assert r.stderr.splitlines()[0].startswith("<--gain k>:1:1: gain 'k': scientific notation '1e12' is not allowed")


@pytest.mark.parametrize("command", ["controller", "simulate"])
def test_an_invariant_undefined_at_q_d_is_a_located_error(command: str, tmp_path: Path) -> None:
    # z = q2 + gam1 q1 + 1/q1 has no value at q_d = 0 (found by the controller fuzz campaign)
    path = tmp_path / "pole.yaml"
    path.write_text(WHEEL.read_text().replace('expr: "q2 + gam1*q1"', 'expr: "q2 + gam1*q1 + 1/q1"'))
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if "1/q1" in t)
    extra = ["--allow-fail"] if command == "controller" else ["--t", "1"]
    r = invoke(command, path, "--gain", "k=5", *extra)
    assert r.exit_code == 2
    assert r.stderr.startswith(f"{path}:{line}:5: invariants[1]: z_1(q_d) = zoo is not a finite real number")


@pytest.mark.parametrize("command", ["controller", "simulate"])
def test_a_law_term_undefined_after_set_is_a_located_error(command: str) -> None:
    # phi = 0 divides J2 of the ball and beam by zero (found by the controller fuzz campaign)
    path = ROOT / "systems" / "ball_beam.yaml"
    line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if t.startswith("J2:"))
    extra = ["--allow-fail"] if command == "controller" else ["--t", "1"]
    r = invoke(command, path, "--gain", "k=30", "--set", "phi=0", *extra)
    assert r.exit_code == 2
    assert r.stderr.startswith(f"{path}:{line}:1: J2: the control law's term J2 is undefined: it contains zoo")


@pytest.mark.parametrize(("command", "verb"), [("controller", "export"), ("simulate", "simulate")])
def test_free_parameters_are_refused_naming_the_file(command: str, verb: str) -> None:
    r = invoke(command, WHEEL, "--gain", "k=5", "--set", "I2=null")
    assert r.exit_code == 2
    assert r.stderr.splitlines() == [f"{WHEEL}: cannot {verb} with free parameters I2: give values with --set"]
