"""Fuzzing ``idapbc check`` with mutated system files.

Seeded mutations of the bundled systems (token substitutions, deletions, numeric
blow-ups, name swaps, structural YAML changes, non-smooth or complex terms) go
through ``check`` in one worker process, one file at a time, with a generous
per-file hang guard.  Whatever the verdict, nothing may be an internal error
(exit 4, or an exception escaping the command), nothing may hang, and every line
of an exit-2 answer must be located (``FILE:LINE:COL: message``).

The number of cases is bounded (``CASES``), not the wall time.  Run this file as
a script for a larger campaign: ``python tests/test_fuzz.py --cases 3000 --seed 1``.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import select
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BASES = sorted((ROOT / "systems").glob("*.yaml")) + [ROOT / "tests" / "data" / "coupled_stable.yaml"]
CASES = 120  #: cases in the test suite (well under a minute on the 2-core development machine)
HANG_GUARD = 120.0  #: seconds one file may take before the case counts as a hang
MEMORY_CAP = 3 << 30  #: bytes of address space for the worker (a blow-up fails, not the machine)
LOCATED = re.compile(r"^\S.*:\d+:\d+: \S")

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*|\d+(?:\.\d+)?")
_SPECIAL_NAMES = ["sin", "pi", "E", "I", "S", "N", "Q", "O", "exp", "e", "lambda", "None", "p1", "k"]
_BLOWUPS = [
    "10**64", "(10**64)**64", "2**(10**64)", "exp(10**9)", "exp(exp(exp(exp(10))))", "1/10**300",
    "10**300", "0", "-1", "1/0", "sin(exp(10**9))", "9**9**9**9", "(1/10**20)", "123456789012345678901234567890",
]  # fmt: skip
_TERMS = [
    " + abs(q1)", " - 4*q1*abs(q1)", " + (q1**2)**(3/4)", " + sqrt(-q1**2)", " + sqrt(q1)", " + log(q1)",
    " + 1/q1", " + 10**20*q2", " + pi*q1", " + acos(q1 + 1)", " * exp(1000*q1)", "**64",
]  # fmt: skip
_STRUCTURAL = [
    lambda ln: ln + "\n" + ln,  # duplicate a line (duplicate keys, extra rows)
    lambda ln: "  " + ln,  # indent
    lambda ln: ln.lstrip(),  # dedent
    lambda ln: ln.replace(": ", ": !!str ", 1),
    lambda ln: ln.replace(": ", ": &a ", 1) + "\nextra: *a",
    lambda ln: ln.replace('"', ""),  # unquote
    lambda ln: ln.replace("[", "[[", 1),
    lambda ln: ln.replace("]", "", 1),
    lambda ln: ln.replace(": ", ": [", 1) + "]",
    lambda ln: ln.replace(": ", ": {x: ", 1) + "}",
    lambda ln: ln + "\x00",
    lambda ln: ln.replace(":", "", 1),
    lambda ln: ln + " #",
    lambda ln: ln.replace(",", ", ", 1).replace("0", "yes", 1),
]


def mutate(text: str, rng: random.Random) -> str:
    """One to three seeded mutations of a system file's text."""
    for _ in range(rng.randint(1, 3)):
        lines = text.split("\n")
        kind = rng.randrange(7)
        tokens = list(_TOKEN.finditer(text))
        if kind == 0 and tokens:  # token substitution
            t = rng.choice(tokens)
            other = rng.choice([m.group() for m in tokens] + _SPECIAL_NAMES + _BLOWUPS)
            text = text[: t.start()] + other + text[t.end() :]
        elif kind == 1:  # deletion: a line or a span
            if rng.random() < 0.5 and len(lines) > 1:
                del lines[rng.randrange(len(lines))]
                text = "\n".join(lines)
            else:
                a = rng.randrange(len(text))
                text = text[:a] + text[a + rng.randint(1, 12) :]
        elif kind == 2:  # numeric blow-up
            nums = [m for m in tokens if m.group()[0].isdigit()]
            if nums:
                t = rng.choice(nums)
                text = text[: t.start()] + rng.choice(_BLOWUPS) + text[t.end() :]
        elif kind == 3:  # name swap, everywhere
            names = sorted({m.group() for m in tokens if not m.group()[0].isdigit()})
            if len(names) >= 2:
                a, b = rng.sample(names, 2)
                swap = {a: b, b: a}
                text = re.sub(rf"\b({re.escape(a)}|{re.escape(b)})\b", lambda m, sw=swap: sw[m.group()], text)
        elif kind == 4:  # structural YAML change
            i = rng.randrange(len(lines))
            lines[i] = rng.choice(_STRUCTURAL)(lines[i])
            text = "\n".join(lines)
        elif kind == 5:  # a hostile term in an expression
            quoted = list(re.finditer(r'"[^"\n]*"', text))
            if quoted:
                q = rng.choice(quoted)
                text = text[: q.end() - 1] + rng.choice(_TERMS) + text[q.end() - 1 :]
        else:  # a hostile parameter
            value = rng.choice(_BLOWUPS + ["a_1", "sqrt(a_1**2 - 9/16)", "2**a_1", "sin(a_1)*cos(a_1)"])
            text = text.replace("parameters:\n", f'parameters:\n  a_1: "{value}"\n  a_2: "a_1**64"\n', 1)
    return text


def cases(count: int, seed: int) -> Iterator[tuple[str, str]]:
    """``(base name, mutated text)`` for ``count`` seeded cases."""
    rng = random.Random(seed)
    texts = [(p.name, p.read_text()) for p in BASES]
    for _ in range(count):
        name, text = rng.choice(texts)
        yield name, mutate(text, rng)


_WORKER = r"""
import json, sys
from typer.testing import CliRunner
from idapbc_cli.cli import app
runner = CliRunner()
for line in sys.stdin:
    job = json.loads(line)  # a file for check, or a whole command line
    r = runner.invoke(app, ["check", job] if isinstance(job, str) else job)
    internal = r.exception is not None and not isinstance(r.exception, SystemExit)
    code = 4 if internal else r.exit_code
    why = f"{type(r.exception).__name__}: {r.exception}" if internal else ""
    print(json.dumps({"code": code, "stderr": r.stderr, "why": why}), flush=True)
"""


def _memory_cap() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_CAP, MEMORY_CAP))


class Worker:
    """One Python process running ``check`` on file after file (imports paid once)."""

    def __init__(self) -> None:
        env = dict(os.environ, NO_COLOR="1", COLUMNS="100")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True, cwd=ROOT, env=env, preexec_fn=_memory_cap,
        )  # fmt: skip

    def run(self, path: str | list[str]) -> dict[str, object] | None:
        """The answer for ``check path`` (or the command line ``path``), or None when it did
        not come within :data:`HANG_GUARD`."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        died = {"code": 4, "stderr": "", "why": "the worker died (memory cap or crash)"}
        try:
            self.proc.stdin.write(json.dumps(path) + "\n")
            self.proc.stdin.flush()
        except OSError:
            return died
        ready, _, _ = select.select([self.proc.stdout], [], [], HANG_GUARD)
        if not ready:
            return None
        line = self.proc.stdout.readline()
        return json.loads(line) if line else died

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()


def problems_of(answer: dict[str, object] | None) -> list[str]:
    """What is wrong with one answer (empty when nothing is)."""
    if answer is None:
        return [f"no answer within {HANG_GUARD:g} s"]
    if answer["code"] == 4:
        return [f"internal error {answer['why']} {str(answer['stderr'])[-300:]}"]
    if answer["code"] not in (0, 1, 2, 3):
        return [f"exit code {answer['code']}"]
    if answer["code"] == 2:
        lines = [ln for ln in str(answer["stderr"]).splitlines() if ln.strip()]
        if not lines:
            return ["exit 2 with nothing on stderr"]
        return [f"unlocated: {ln}" for ln in lines if not LOCATED.match(ln)]
    return []


def campaign(count: int, seed: int, keep: Path | None = None) -> tuple[dict[int, int], list[tuple[str, str, list[str]]]]:
    """Run ``count`` cases; return exit-code counts and the failing cases."""
    codes: dict[int, int] = {}
    failures: list[tuple[str, str, list[str]]] = []
    worker = Worker()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for i, (base, text) in enumerate(cases(count, seed)):
                path = Path(tmp) / f"case{i}.yaml"
                path.write_text(text)
                answer = worker.run(str(path))
                found = problems_of(answer)
                if answer is not None:
                    codes[int(answer["code"])] = codes.get(int(answer["code"]), 0) + 1  # type: ignore[call-overload]
                if found:
                    failures.append((base, text, found))
                    if keep is not None:
                        (keep / f"case{seed}_{i}.yaml").write_text(text)
                if answer is None or not worker.alive:  # a hung or dead worker takes no more cases
                    worker.close()
                    worker = Worker()
    finally:
        worker.close()
    return codes, failures


def test_mutated_systems_never_crash_hang_or_answer_unlocated() -> None:
    codes, failures = campaign(CASES, seed=20251215)
    assert not failures, "\n\n".join(f"{b}: {p}\n{t}" for b, t, p in failures[:3])
    assert sum(codes.values()) == CASES
    assert codes.get(2, 0) > 0  # the mutations do reach the error paths


def test_the_mutator_is_seeded_and_changes_the_files() -> None:
    first = list(cases(10, seed=3))
    assert first == list(cases(10, seed=3))
    originals = {p.name: p.read_text() for p in BASES}
    assert sum(text != originals[name] for name, text in first) >= 8


# ---------------------------------------------------------------------------
# invariants: mutated files (names, expressions, structure) and options
# ---------------------------------------------------------------------------

INVARIANT_CASES = 40  #: cases of the invariants campaign in the suite


def invariants_cases(count: int, seed: int, tmp: Path) -> Iterator[tuple[str, str, list[str]]]:
    """``(base name, mutated text, command line)``: ``idapbc invariants`` on a mutated file
    with seeded options (``--json``, ``-o``, ``--set`` of a parameter to a blow-up or to
    null, a short ``--deadline``)."""
    rng = random.Random(seed)
    for i, (name, text) in enumerate(cases(count, seed)):
        path = tmp / f"inv{i}.yaml"
        args = ["invariants", str(path)]
        kind = rng.randrange(5)
        if kind == 1:
            args.append("--json")
        elif kind == 2:
            args += ["-o", str(tmp / f"inv{i}.out.yaml")]
        elif kind == 3:
            names = re.findall(r"^  ([A-Za-z_][A-Za-z0-9_]*):", text, flags=re.M) or ["a"]
            args += ["--set", f"{rng.choice(names)}={rng.choice([*_BLOWUPS, 'null', '3'])}"]
        elif kind == 4:
            args += ["--deadline", rng.choice(["0.05", "0.5"])]
        yield name, text, args


def invariants_problems(answer: dict[str, object] | None) -> list[str]:
    """What is wrong with one invariants answer: as :func:`problems_of`, except that an
    exit-2 line may name the option it is about (``--set g: unknown parameter``), as
    the controller's may (``_CTRL_OK_2``)."""
    if answer is None or answer["code"] != 2:
        return problems_of(answer)
    lines = [ln for ln in str(answer["stderr"]).splitlines() if ln.strip()]
    return [f"unlocated: {ln}" for ln in lines if not _CTRL_OK_2.match(ln)] or ([] if lines else ["exit 2, stderr empty"])


def invariants_campaign(count: int, seed: int) -> tuple[dict[int, int], list[tuple[str, str, list[str]]]]:
    """Run ``count`` invariants cases; exit-code counts and the failing cases (base, args, problems)."""
    codes: dict[int, int] = {}
    failures: list[tuple[str, str, list[str]]] = []
    worker = Worker()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for base, text, args in invariants_cases(count, seed, Path(tmp)):
                Path(args[1]).write_text(text)
                answer = worker.run(args)
                found = invariants_problems(answer)
                if answer is not None:
                    codes[int(answer["code"])] = codes.get(int(answer["code"]), 0) + 1  # type: ignore[call-overload]
                if found:
                    failures.append((base, " ".join(args[2:]) + "\n" + text, found))
                if answer is None or not worker.alive:
                    worker.close()
                    worker = Worker()
    finally:
        worker.close()
    return codes, failures


def test_invariants_of_mutated_systems_never_crash_hang_or_answer_unlocated() -> None:
    # Issue 23, done when: the seeded fuzz test also mutates invariants' inputs and options.
    codes, failures = invariants_campaign(INVARIANT_CASES, seed=20261221)
    assert not failures, "\n\n".join(f"{b}: {p}\n{t}" for b, t, p in failures[:3])
    assert sum(codes.values()) == INVARIANT_CASES
    assert codes.get(2, 0) > 0 and codes.get(0, 0) > 0  # both the error paths and derivations are reached


# ---------------------------------------------------------------------------
# controller: mutated names, expressions and options; the generated code is compiled and called
# ---------------------------------------------------------------------------
#
# Self-contained: its own bases, mutator, worker and checks.  A case is a system file
# (a base of systems/ with hostile or unusual names, system names, directory names and
# expression terms) plus controller options (--lang, --gain, --kv, --name, --correct,
# --allow-fail, --set, -o into a device or to stdout).  Besides the answer rules of the check
# campaign (exit 2 lines located, or naming an option), an export must be code: C
# compiles with ``cc -std=c99 -Wall -Wextra -Werror`` (the .c, and its header through a
# driver) and defines only its own symbols; Python imports without printing and ``u()``
# returns M floats at two points; LaTeX has only comments before its align environment
# and no TeX primitive in it.  Nothing is written but the -o file and its header.

CTRL_BASES = [ROOT / "systems" / f"{n}.yaml" for n in ("inertia_wheel", "cable_robot", "ball_beam")]
CTRL_CASES = 40  #: controller cases in the test suite (about 30 s on the 2-core machine)
CC = shutil.which("cc") or shutil.which("gcc")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror"]
_HOSTILE_NAMES = [
    "k */ int injected; /*", "x}\\input{/etc/passwd}\\iffalse{", "a??/", "q1\nimport os", "lambda",
    "pi", "int", "double", "main", "u", "q_1", "w_0", "p_1", "K", "N", "M", "C", "G", "A", "s", "i",
    "j", "dH", "inner", "fabs", "pow", "Z_STAR", "SYSTEM", "numpy", "x" * 200, "_x", "Q1",
]  # fmt: skip
_SYSTEM_NAMES = [
    "a /* b */ c", "end */ int injected; /*", "trigraph ??/", "x??=y ???/", "bidi \u202e rev \u2066",
    "line\nbreak\r\u2028 sep", "tail\\", "coding: utf-7 +AAo-INJECTED = 1", "x}\\input{/etc/passwd}",
    "**//**/*", "%", "#include <stdio.h>", '"""', "'''", "\u00e9 \u00fc \u65e5\u672c", "",
]  # fmt: skip
_DIRS = ["*x??", "y*", "??", "a b", "%", "\u202e", "-o"]
_CTRL_TERMS = [
    " + (q1/eps)**4", " + (q1/eps)**8", " + 10**40*q1**2", " + q1**2/10**40", " + exp(q1)",
    " + sec(q1)", " + atan2(q1, 2)", " + abs(q1)", " + sqrt(q1**2 + 1)",
    " + 123456789012345678901234567890*q1**2",
]  # fmt: skip
_GAIN_VALUES = ["5", "0.5", "1000000000000", "30", "-1", "0", "nan", "1/0", "pi", "1/3", "10**20", "1e13", "x"]
_KV_VALUES = ["1", "2", "1e-3", "1e12", "1e13", "1e200", "1e308", "0", "-1", "nan", "inf"]
_SET_VALUES = ["2", "1/3", "0", "-1", "null", "10**60", "sin(1)", "x y", "1e5", "pi"]
_C_NAMES = ["law", "main", "int", "1x", "a b", "u", "x" * 100, "_", "sin"]
_TEX_PRIMITIVES = re.compile(r"\\(input|include|write|immediate|openout|openin|read|def|catcode|csname|special)\b")
_CTRL_OK_2 = re.compile(r"^(\S.*:\d+:\d+: \S|--?[a-z][a-z-]*:? |.*\.yaml: \S)")


def _yaml_quote(text: str) -> str:
    return '"' + text.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'


def controller_cases(count: int, seed: int) -> Iterator[dict[str, Any]]:
    """``count`` seeded cases: ``{"base", "text", "dirs", "args", "out", "lang"}`` (args without file, -o)."""
    rng = random.Random(seed)
    texts = [(p.name, p.read_text()) for p in CTRL_BASES]
    for _ in range(count):
        base, text = rng.choice(texts)
        coords = re.search(r"^coordinates: \[(.*)\]", text, re.M)
        names = [c.strip() for c in coords.group(1).split(",")] if coords else ["q1"]
        gains = sorted(set(re.findall(r"gain: (\w+)", text)))
        block = text.split("parameters:\n", 1)[1].split("\nM:", 1)[0] if "parameters:\n" in text else ""
        params = re.findall(r"^  (\w+):", block, re.M)
        for _ in range(rng.randint(1, 3)):
            kind = rng.randrange(6)
            if kind == 0:  # rename a coordinate, gain or parameter everywhere
                old = rng.choice(names + gains + params)
                new = rng.choice(_HOSTILE_NAMES)
                shown = new if re.fullmatch(r"[A-Za-z_]\w*", new) else _yaml_quote(new)
                text = re.sub(rf"(?<![\w.]){re.escape(old)}(?!\w)", lambda m, s=shown: s, text)
            elif kind == 1:  # the system name
                name = "name: " + _yaml_quote(rng.choice(_SYSTEM_NAMES))
                text = re.sub(r"^name: .*$", lambda m, s=name: s, text, count=1, flags=re.M)
            elif kind == 2:  # a term in V or in an invariant
                m = re.search(rf'{rng.choice(["V: ", "expr: "])}"([^"\n]*)"', text)
                if m:
                    term = rng.choice(_CTRL_TERMS).replace("q1", names[0])
                    text = text[: m.end(1)] + term + text[m.end(1) :]
                    if "eps" in term:
                        eps = f'  eps: "1/10**{rng.choice([5, 20, 50])}"\n'
                        text = text.replace("parameters:\n", "parameters:\n" + eps, 1)
            elif kind == 3 and rng.random() < 0.5:  # one mutation of the check campaign
                text = mutate(text, rng)
            # otherwise: the options alone
        lang = rng.choice(["python", "c", "latex"])
        args = ["--lang", lang]
        if rng.random() < 0.85:
            pool = _GAIN_VALUES[:4] if rng.random() < 0.7 else _GAIN_VALUES
            for g in sorted(set(re.findall(r"gain: (\w+)", text))) or gains:
                args += ["--gain", f"{g}={rng.choice(pool)}"]
        if rng.random() < 0.4:
            args.append(f"--kv={rng.choice(_KV_VALUES[:4] if rng.random() < 0.5 else _KV_VALUES)}")
        if rng.random() < 0.25:
            args += ["--name", rng.choice(_C_NAMES)]
        if rng.random() < 0.15:
            args.append("--correct")
        if rng.random() < 0.15 and params:
            args += ["--set", f"{rng.choice(params)}={rng.choice(_SET_VALUES)}"]
        if rng.random() < 0.7:
            args.append("--allow-fail")
        out = rng.choice(["law", "law", "law", "law", "devnull", "stdout"])
        dirs = [rng.choice(_DIRS)] if rng.random() < 0.3 else []
        yield {"base": base, "text": text, "dirs": dirs, "args": args, "out": out, "lang": lang}


_CTRL_WORKER = r"""
import contextlib, importlib.util, io, json, sys, traceback
import numpy as np
from typer.testing import CliRunner
from idapbc_cli.cli import app
runner = CliRunner()
for line in sys.stdin:
    job = json.loads(line)
    r = runner.invoke(app, ["controller", job["file"], *job["args"]])
    internal = r.exception is not None and not isinstance(r.exception, SystemExit)
    code = 4 if internal else r.exit_code
    why = "".join(traceback.format_exception(r.exception))[-800:] if internal else ""
    called = ""
    if code == 0 and job["lang"] == "python" and job["out"]:
        try:
            spec = importlib.util.spec_from_file_location("fuzz_law", job["out"])
            mod = importlib.util.module_from_spec(spec)
            printed = io.StringIO()
            with contextlib.redirect_stdout(printed), np.errstate(all="ignore"):
                spec.loader.exec_module(mod)
                us = [np.asarray(mod.u(mod.Q_D + d, np.full(mod.N, d))) for d in (0.0, 0.05)]
            if not all(u.shape == (mod.M,) and u.dtype.kind == "f" for u in us) or printed.getvalue():
                called = f"u() gave {us!r}, printed {printed.getvalue()!r}"
        except BaseException as exc:
            called = f"{type(exc).__name__}: {exc}"[:400]
    print(json.dumps({"code": code, "stderr": r.stderr, "why": why, "called": called}), flush=True)
"""


class ControllerWorker(Worker):
    """One process running ``controller`` case after case (and importing the Python it wrote)."""

    def __init__(self) -> None:
        env = dict(os.environ, NO_COLOR="1", COLUMNS="100")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _CTRL_WORKER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, text=True, cwd=ROOT, env=env, preexec_fn=_memory_cap,
        )  # fmt: skip

    def job(self, job: dict[str, Any]) -> dict[str, Any] | None:
        """The answer for one job, or None after :data:`HANG_GUARD` seconds."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        died = {"code": 4, "stderr": "", "why": "the worker died (memory cap or crash)", "called": ""}
        try:
            self.proc.stdin.write(json.dumps(job) + "\n")
            self.proc.stdin.flush()
        except OSError:
            return died
        ready, _, _ = select.select([self.proc.stdout], [], [], HANG_GUARD)
        if not ready:
            return None
        line = self.proc.stdout.readline()
        return json.loads(line) if line else died


def _c_problems(out: Path) -> list[str]:
    """What is wrong with an exported C file and its header (empty when nothing is)."""
    if CC is None:
        return []
    obj = out.parent / "law.o"
    res = subprocess.run([CC, *CFLAGS, "-c", out.name, "-o", obj.name], capture_output=True, text=True, cwd=out.parent)
    if res.returncode != 0:
        return [f"cc: {res.stderr[-600:]}"]
    found = []
    driver = out.parent / "driver.c"
    driver.write_text('#include "law.h"\n#include "law.c"\nint main(void) { return 0; }\n')
    res = subprocess.run([CC, *CFLAGS, "-fsyntax-only", driver.name], capture_output=True, text=True, cwd=out.parent)
    if res.returncode != 0:
        found.append(f"cc (header): {res.stderr[-600:]}")
    nm = subprocess.run(["nm", "-g", "--defined-only", obj.name], capture_output=True, text=True, cwd=out.parent)
    symbols = {ln.split()[-1] for ln in nm.stdout.splitlines() if ln.strip()}
    prefixes = {s[: -len("_u")] for s in symbols if s.endswith("_u")}
    allowed = {f"{p}_{x}" for p in prefixes for x in ("u", "u_qdot", "mass", "K", "q_d", "z_star", "Kv", "C", "domain_lo", "domain_hi")}
    if len(prefixes) != 1 or symbols - allowed:
        found.append(f"symbols defined: {sorted(symbols)}")
    for p in (obj, driver):
        p.unlink(missing_ok=True)
    return found


def _latex_problems(text: str) -> list[str]:
    head, sep, body = text.partition("\\begin{align}")
    found = [f"not a comment: {ln!r}" for ln in head.splitlines() if not ln.startswith("%")]
    if not sep:
        found.append("no align environment")
    primitive = _TEX_PRIMITIVES.search(body)
    if primitive:
        found.append(f"TeX primitive in the body: {primitive.group()}")
    return found


def controller_problems(case: dict[str, Any], answer: dict[str, Any] | None, where: Path, out: Path | None) -> list[str]:
    """What is wrong with one controller case (empty when nothing is)."""
    if answer is None or answer["code"] not in (0, 1, 2, 3):
        return problems_of(answer)
    found: list[str] = []
    code = answer["code"]
    if code == 2:  # located in the file, or naming an option
        lines = [ln for ln in str(answer["stderr"]).splitlines() if ln.strip()]
        found += [f"unlocated: {ln}" for ln in lines if not _CTRL_OK_2.match(ln)] or ([] if lines else ["exit 2, stderr empty"])
    written = {p.name for p in where.iterdir() if p.name != "sys.yaml" and not p.is_dir()}
    allowed = set()
    if out is not None:
        allowed.add(out.name)  # the -o file itself (or the link to /dev/null)
        if case["out"] == "law" and case["lang"] == "c" and code == 0:
            allowed.add("law.h")
    if written - allowed:
        found.append(f"files written beside the output: {sorted(written - allowed)}")
    if case["out"] == "devnull" and case["lang"] == "c" and code == 0:
        found.append("C written to a device (its header has nowhere to go): exit 0")
    if code != 0 or case["out"] != "law" or out is None:
        return found
    if answer.get("called"):
        found.append(f"python: {answer['called']}")
    if case["lang"] == "c":
        found += _c_problems(out)
    elif case["lang"] == "latex":
        found += _latex_problems(out.read_text())
    return found


def controller_campaign(count: int, seed: int, keep: Path | None = None) -> tuple[dict[int, int], list[tuple[str, str, list[str]]]]:
    """Run ``count`` controller cases; return exit-code counts and the failing cases."""
    codes: dict[int, int] = {}
    failures: list[tuple[str, str, list[str]]] = []
    worker = ControllerWorker()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for i, case in enumerate(controller_cases(count, seed)):
                where = Path(tmp, f"c{i}", *case["dirs"])
                where.mkdir(parents=True)
                path = where / "sys.yaml"
                path.write_text(case["text"], encoding="utf-8", errors="surrogateescape")
                out: Path | None = where / ("law" + {"python": ".py", "c": ".c", "latex": ".tex"}[case["lang"]])
                if case["out"] == "devnull":
                    out.symlink_to("/dev/null")  # type: ignore[union-attr]
                elif case["out"] == "stdout":
                    out = None
                args = [*case["args"], *(["-o", str(out)] if out is not None else [])]
                importable = str(out) if case["out"] == "law" and out is not None else ""
                answer = worker.job({"file": str(path), "args": args, "lang": case["lang"], "out": importable})
                found = controller_problems(case, answer, where, out)
                if answer is not None:
                    codes[int(answer["code"])] = codes.get(int(answer["code"]), 0) + 1
                if found:
                    failures.append((f"{case['base']} {' '.join(args)}", case["text"], found))
                    if keep is not None:
                        (keep / f"ctrl{seed}_{i}.yaml").write_text(case["text"], errors="surrogateescape")
                        (keep / f"ctrl{seed}_{i}.json").write_text(json.dumps({"args": args, "dirs": case["dirs"]}))
                if answer is None or not worker.alive:
                    worker.close()
                    worker = ControllerWorker()
    finally:
        worker.close()
    return codes, failures


def test_controller_exports_of_mutated_systems_compile_run_and_stay_code() -> None:
    codes, failures = controller_campaign(CTRL_CASES, seed=20261221)
    assert not failures, "\n\n".join(f"{b}: {p}\n{t}" for b, t, p in failures[:3])
    assert sum(codes.values()) == CTRL_CASES
    assert codes.get(0, 0) > 0 and codes.get(2, 0) > 0  # both exports and refusals are reached


def test_the_controller_mutator_is_seeded_and_reaches_names_expressions_and_options() -> None:
    first = list(controller_cases(40, seed=5))
    assert first == list(controller_cases(40, seed=5))
    originals = {p.name: p.read_text() for p in CTRL_BASES}
    assert sum(c["text"] != originals[c["base"]] for c in first) >= 20
    assert {c["lang"] for c in first} == {"python", "c", "latex"}
    assert any(c["out"] == "devnull" for c in first) and any("--kv" in " ".join(c["args"]) for c in first)


# merge and report: hostile names, edited shards, options (issue 23)
# ---------------------------------------------------------------------------
#
# Self-contained: shards of one small sweep of tests/data/toy.yaml are made once, then
# each case edits one or two of them (a verdict flipped, a digit changed, lines cut,
# moved or duplicated, identity fields and JSON indices of other types, a CSV's sidecar
# edited or removed, sometimes with the digest recomputed as docs/ci.md documents it, so
# the checks after the digest are reached too), renames them (newlines, bytes that are not UTF-8, a leading '-') and
# varies the options.  merge must never exit 4; an exit 2 names a file it was given
# (or is about the whole set of shards); an exit 0 or 1 writes exactly the merge of the
# untouched shards.  report gets hostile names, descriptions, sources and file names:
# never exit 4, exit-2 lines located, and no text of the file may start a markdown
# block or open raw HTML.  Bounded by case count: ``MERGE_CASES`` and ``REPORT_CASES``.

MERGE_CASES = 300  #: merge cases in the suite (about 8 s)
REPORT_CASES = 50  #: report cases in the suite (about 15 s)
_TOY = ROOT / "tests" / "data" / "toy.yaml"
_GRID = "k=1:100:7"
_HOSTILE_NAMES = [
    "a\nb", "-o", "--require", " sp ace ", "\u202egnp.csv", "`tick`", "a|b", "<script>x", "x" * 180,
    os.fsdecode(b"bad\xff\xfe"), "# head", "[l](javascript:x)",
]  # fmt: skip
_MARK = "INJ"
_HOSTILE_TEXT = [
    f"\\n# {_MARK}", f"\\n```\\n{_MARK}", f"</details>{_MARK}", f"<script>{_MARK}</script>", f"<!-- {_MARK}",
    f"\\n- {_MARK}", f"\\n1. {_MARK}", f"\\n> {_MARK}", f"\\n|{_MARK}|x|", f"[{_MARK}](http://e.vil)", "\\ud800",
    "\\t\\r\\n\\n", f"\\n===\\n{_MARK}", "&amp;", "\\u202e", f"\\n    {_MARK}", "`" * 5, "\\\\",
]  # fmt: skip


def _resign_csv(data: bytes, side: dict[str, Any]) -> dict[str, Any]:
    """The sidecar ``side`` with the sha256 and size of ``data``."""
    return {**side, "digest": "sha256:" + hashlib.sha256(data).hexdigest(), "bytes": len(data)}


def _resign_json(doc: Any) -> Any:
    if isinstance(doc, dict) and isinstance(doc.get("rows"), list):
        h = hashlib.sha256()
        for k, v in doc.items():
            if k not in ("rows", "summary", "digest"):
                h.update(f"{json.dumps(k)}: {json.dumps(v)}\n".encode())
        for r in doc["rows"]:
            h.update((json.dumps(r) + "\n").encode())
        doc["digest"] = f"sha256:{h.hexdigest()}"
    return doc


def _edit_csv(
    data: bytes, other: bytes, side: dict[str, Any], oside: dict[str, Any], rng: random.Random
) -> tuple[bytes, bytes, dict[str, Any] | None, dict[str, Any], bool]:
    """One edit of a CSV shard ``data`` (and its sidecar ``side``; None: removed)."""
    side = json.loads(json.dumps(side))
    lines = data.split(b"\n")
    rows = [i for i, ln in enumerate(lines) if ln[:1].isdigit()]
    kind = rng.randrange(13)
    if kind == 0:
        data = data.replace(b",fail,", b",pass,", 1) if b",fail," in data else data.replace(b",pass,", b",fail,", 1)
    elif kind == 1 and rows:
        i = rng.choice(rows)
        digits = [k for k, c in enumerate(lines[i]) if chr(c).isdigit()]
        k = rng.choice(digits)
        lines[i] = lines[i][:k] + str((lines[i][k] - 47) % 10).encode() + lines[i][k + 1 :]
        data = b"\n".join(lines)
    elif kind == 2:
        del lines[rng.randrange(len(lines))]
        data = b"\n".join(lines)
    elif kind == 3:
        i = rng.randrange(len(lines))
        lines.insert(i, lines[i])
        data = b"\n".join(lines)
    elif kind == 4:
        data = data[: rng.randrange(len(data))]
    elif kind == 5 and rows:  # a formula cell, digest recomputed: merged, neutralised
        i = rng.choice(rows)
        cells = lines[i].split(b",")
        j = rng.randrange(2, len(cells))
        cells[j] = rng.choice([b"=HYPERLINK(x)", b"+cmd", b"-x", b"@SUM(A1)", b"-1.5e3", b"=1"])
        lines[i] = b",".join(cells)
        data = b"\n".join(lines)
    elif kind == 6 and rows:  # a row moved into the other shard, both digests recomputed
        i = rng.choice(rows)
        moved = lines.pop(i)
        o = other.split(b"\n")
        o.insert(2, moved)
        data, other = b"\n".join(lines), b"\n".join(o)
        oside = _resign_csv(other, oside)
    elif kind == 7:  # an identity field of the sidecar
        field = rng.choice(["shard", "total", "rows", "system"])
        side["sweep"][field] = rng.choice(["1", "0/0", "-1", "x", "99", "1/2/3", "", 1, None])
    elif kind == 8:
        data = data + rng.choice([b"junk\n", b"5,1,pass\n", b"\n", b"# idapbc.sweep/1 digest=sha256:00\n"])
    elif kind == 9:
        side[rng.choice(["digest", "bytes", "schema", "sweep"])] = rng.choice(["sha256:0", "md5:", "", -1, None, [], 1.5])
    elif kind == 10:
        k = rng.randrange(len(data))
        data = data[:k] + rng.choice([b"\xff", b"\x00", b"\r", b"\"", b"\r\n"]) + data[k:]
    elif kind == 11:
        data = data.replace(b"\n", b"\r\n")
    else:  # index cells of other kinds, digest recomputed
        if rows:
            i = rng.choice(rows)
            cells = lines[i].split(b",")
            cells[0] = rng.choice([b"1.5", b"-1", b"99", b"x", b"", b"1e3", b" 2", b"True"])
            lines[i] = b",".join(cells)
            data = b"\n".join(lines)
    resigned = kind == 6 or rng.random() < 0.4
    if resigned and kind != 9:
        side = _resign_csv(data, side)
    if rng.random() < 0.05:
        return data, other, None, oside, resigned
    return data, other, side, oside, resigned


def _edit_json(doc: Any, rng: random.Random) -> tuple[Any, bool]:
    rows = doc["rows"]
    kind = rng.randrange(10)
    odd: list[Any] = [1.5, True, "1", None, [], {}, -1, 10**30, 2, float("nan")]
    if kind == 0 and rows:
        r = rng.choice(rows)
        r["verdict"] = rng.choice(["pass", "fail", "PASS", None, 1])
    elif kind == 1 and rows:
        rng.choice(rows)["index"] = rng.choice(odd)
    elif kind == 2 and rows:
        r = rng.choice(rows)
        r.pop(rng.choice(list(r)))
    elif kind == 3:
        doc["sweep"][rng.choice(list(doc["sweep"]))] = rng.choice([1, None, [], "a/b", "0/0", "-1/2", "1/1", "x"])
    elif kind == 4:
        doc["rows"] = rng.choice([5, "rows", {}, [1, 2], [[]], None])
    elif kind == 5:
        doc = rng.choice([[doc], 5, "x", None, {"schema": "idapbc.sweep/1"}])
    elif kind == 6:
        doc.pop(rng.choice(list(doc)))
    elif kind == 7:
        doc["columns"] = rng.choice([["index"], "index", [1, 2, 3], [*doc["columns"], "verdict"]])
    elif kind == 8 and rows:
        rng.choice(rows)[rng.choice(["feasible", "case", "rho", "failed_check"])] = rng.choice(odd)
    resigned = rng.random() < 0.5
    if resigned:
        doc = _resign_json(doc)
    return doc, resigned


def _json_bytes(doc: Any, rng: random.Random) -> bytes:
    text = json.dumps(doc, indent=rng.choice([None, 2]))
    if rng.random() < 0.1:
        text = text[: rng.randrange(len(text) + 1)]
    elif rng.random() < 0.05:
        text = "[" * 50000
    return text.encode()


_SIDES: list[dict[str, Any]] = []  #: the sidecars of the CSV shards of _shard_set


def _shard_set(tmp: Path) -> dict[str, tuple[list[bytes], bytes]]:
    """``fmt -> ([shard 0 bytes, shard 1 bytes], the merged bytes)`` of the toy sweep; the
    CSV shards' sidecars are ``_SIDES``."""
    from typer.testing import CliRunner

    from idapbc_cli.cli import app

    runner = CliRunner()
    out: dict[str, tuple[list[bytes], bytes]] = {}
    _SIDES.clear()
    for fmt in ("csv", "json"):
        parts = []
        for i in range(2):
            p = tmp / f"ref{i}.{fmt}"
            r = runner.invoke(app, ["sweep", str(_TOY), "--grid", _GRID, "--spot-checks", "0", "--format", fmt,
                                    "--shard", f"{i}/2", "-o", str(p)])
            assert r.exit_code == 0, r.output
            parts.append(p.read_bytes())
            if fmt == "csv":
                _SIDES.append(json.loads((tmp / f"ref{i}.csv.meta.json").read_text()))
        r = runner.invoke(app, ["merge", str(tmp / f"ref0.{fmt}"), str(tmp / f"ref1.{fmt}")])
        assert r.exit_code == 0, r.output
        out[fmt] = (parts, r.stdout_bytes)
    return out


_SET_LEVEL = re.compile(
    r"^merge: (the files mix csv and json|the sweep has \d+ shards; missing|points? [\d.]+ (are|is) missing"
    r"|point \d+ appears twice|\d+ rows joined|give the shard outputs)"
)


def merge_problems(
    code: int, stderr: str, out: bytes | None, expected: bytes | None, shown: list[str]
) -> list[str]:
    """What is wrong with one merge answer (empty when nothing is)."""
    if code == 4:
        return [f"internal error: {stderr[-300:]}"]
    if code not in (0, 1, 2):
        return [f"exit code {code}"]
    if code == 2:
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        if not lines:
            return ["exit 2 with nothing on stderr"]
        return [
            f"unlocated: {ln}" for ln in lines
            if not (any(s in ln for s in shown) or _SET_LEVEL.match(ln) or ln.startswith(("-o ", "--require")))
        ]  # fmt: skip
    if expected is not None and out != expected:
        return ["an edited shard was merged: the output differs from the merge of the untouched shards"]
    if out is not None and not out.startswith((b"index,", b"{")):
        return ["exit 0 or 1 without a sweep output"]
    if out is not None and out.startswith(b"{"):  # what merge writes passes the tool's own schema
        from jsonschema import Draft202012Validator

        from idapbc_cli.output.schema import load_schema

        errors = list(Draft202012Validator(load_schema("idapbc.sweep/1")).iter_errors(json.loads(out)))
        if errors:
            return [f"merged JSON violates idapbc.sweep/1: {errors[0].message[:200]}"]
    return []


def merge_case(tmp: Path, ref: dict[str, tuple[list[bytes], bytes]], rng: random.Random) -> tuple[str, list[str]]:
    """One seeded merge case; ``(description, problems)``."""
    from typer.testing import CliRunner

    from idapbc_cli.base.errors import display_path
    from idapbc_cli.cli import app

    fmt = rng.choice(["csv", "json"])
    (a, b), expected = ref[fmt]
    what = [fmt]
    resigned = False
    sides: list[dict[str, Any] | None] = list(_SIDES)
    if rng.random() < 0.8:
        if fmt == "csv":
            if rng.random() < 0.5:
                a, b, sides[0], side1, resigned = _edit_csv(a, b, _SIDES[0], _SIDES[1], rng)
                sides[1] = side1
            else:
                b, a, sides[1], side0, resigned = _edit_csv(b, a, _SIDES[1], _SIDES[0], rng)
                sides[0] = side0
        else:
            which = rng.randrange(2)
            doc, resigned = _edit_json(json.loads((a, b)[which]), rng)
            edited = _json_bytes(doc, rng)
            a, b = (edited, b) if which == 0 else (a, edited)
        what.append("edited, digest recomputed" if resigned else "edited")
    names = [f"s0.{fmt}", f"s1.{fmt}"]
    if rng.random() < 0.3:
        k = rng.randrange(2)
        names[k] = rng.choice(_HOSTILE_NAMES)
        what.append(f"name {names[k]!r}")
    if names[0] == names[1]:
        names[1] = "other-" + names[1]
    case = tmp / f"m{rng.randrange(10**9)}"
    case.mkdir()
    paths = [case / n for n in names]
    for p, data in zip(paths, (a, b), strict=True):
        p.write_bytes(data)
    if fmt == "csv":
        for p, side in zip(paths, sides, strict=True):
            if side is not None:
                p.with_name(p.name + ".meta.json").write_text(json.dumps(side))
        if None in sides:
            what.append("a sidecar removed")
    args = [str(p) for p in paths]
    rng.shuffle(args)
    if rng.random() < 0.1:
        args = args[:1] if rng.random() < 0.5 else [*args, args[0]]
        what.append(f"{len(args)} file(s)")
    opts: list[str] = []
    out_path = None
    if rng.random() < 0.3:
        opts += ["--require", rng.choice(["pass", "feasible", "always"])]
    unchecked = False
    if fmt == "csv" and rng.random() < 0.2:
        opts.append("--allow-missing-meta")
        unchecked = None in sides  # then nothing vouches for the rows: no output to compare
    if rng.random() < 0.3:
        out_path = case / rng.choice(["out", *_HOSTILE_NAMES[:4]])
        opts += ["-o", str(out_path) if rng.random() < 0.9 else str(case / "no" / "dir" / "out")]
    what += opts
    r = CliRunner().invoke(app, ["merge", *opts, *args])
    code = 4 if r.exception is not None and not isinstance(r.exception, SystemExit) else r.exit_code
    if code == 4:
        return " ".join(what), [f"internal error {type(r.exception).__name__}: {r.exception}"]
    written = out_path.read_bytes() if out_path is not None and out_path.is_file() else None
    out = r.stdout_bytes if out_path is None else written
    shown = [display_path(p) for p in args] + list(args)
    return " ".join(what), merge_problems(code, r.stderr, out, None if resigned or unchecked else expected, shown)


def report_problems(code: int, stderr: str, md: str) -> list[str]:
    """What is wrong with one report answer (empty when nothing is)."""
    if code == 4:
        return [f"internal error: {stderr[-300:]}"]
    if code not in (0, 1, 2, 3):
        return [f"exit code {code}"]
    if code == 2:
        lines = [ln for ln in stderr.splitlines() if ln.strip()]
        bad = [ln for ln in lines if not (LOCATED.match(ln) or ln.startswith(("-o ", "--github", "wrote ", "appended ")))]
        return ["exit 2 with nothing on stderr"] if not lines else [f"unlocated: {ln}" for ln in bad]
    found = []
    lines = md.splitlines()
    for k, ln in enumerate(lines):
        if re.match(rf" {{0,3}}(#{{1,6}} |[-*+] |\d+[.)] |> |\||<|=+$){_MARK}", ln) or re.match(r" {4}" + _MARK, ln):
            found.append(f"the file's text starts a block: {ln[:120]}")
        if re.match(r" {0,3}(```|~~~)", ln) and k + 1 < len(lines) and lines[k + 1].startswith(_MARK):
            found.append(f"the file's text opens a code fence: {ln[:120]}")
    # code spans show HTML as text (an escaped backtick opens none)
    prose = re.sub(r"(?<![\\`])(`+)(?!`).*?(?<!`)\1(?!`)", "", md)
    for tag in ("<script", "<!--", "</details>" + _MARK, f"]({'http'}://e.vil)"):
        if tag in prose:
            found.append(f"raw {tag!r} in the markdown")
    return found


def report_case(tmp: Path, rng: random.Random) -> tuple[str, list[str]]:
    """One seeded report case: hostile name/description/source, file name and options."""
    from typer.testing import CliRunner

    from idapbc_cli.cli import app

    text = _TOY.read_text()
    what = []
    for key, old in (("name", "toy"), ("description", "two unit masses, the first one actuated"),
                     ("source", "tests/data (hand derivation)")):  # fmt: skip
        if rng.random() < 0.7:
            new = old + "".join(rng.choice(_HOSTILE_TEXT) for _ in range(rng.randint(1, 3)))
            text = text.replace(f"{key}: {old}", f'{key}: "{new}"', 1)
            what.append(f"{key}={new!r}")
    case = tmp / f"r{rng.randrange(10**9)}"
    case.mkdir()
    name = rng.choice(["toy.yaml", *_HOSTILE_NAMES]) if rng.random() < 0.4 else "toy.yaml"
    f = case / name
    f.write_text(text)
    what.append(f"file {name!r}")
    args = ["report", str(f), "--no-plots"]
    env: dict[str, str] = {}
    target = None
    mode = rng.randrange(3)
    if mode == 1:
        target = case / ("out-" + rng.choice(["summary.md", *_HOSTILE_NAMES[:6]]))
        env["GITHUB_STEP_SUMMARY"] = str(target)
        args.append("--github")
    elif mode == 2:
        target = case / ("out-" + rng.choice(["r.md", *_HOSTILE_NAMES[:6]]))
        args += ["-o", str(target)]
    if rng.random() < 0.2:
        args.insert(2, str(case / "missing.yaml"))
    what += args[3:]
    r = CliRunner().invoke(app, args, env=env)
    code = 4 if r.exception is not None and not isinstance(r.exception, SystemExit) else r.exit_code
    if code == 4:
        return " ".join(what), [f"internal error {type(r.exception).__name__}: {r.exception}"]
    md = target.read_text(encoding="utf-8") if target is not None and target.is_file() else r.stdout
    return " ".join(what), report_problems(code, r.stderr, md)


def merge_report_campaign(merge_cases: int, report_cases: int, seed: int) -> tuple[int, list[tuple[str, list[str]]]]:
    """Run the merge and report cases; return the number run and the failing ones."""
    rng = random.Random(seed)
    failures: list[tuple[str, list[str]]] = []
    with tempfile.TemporaryDirectory() as tmp:
        ref = _shard_set(Path(tmp))
        for _ in range(merge_cases):
            what, found = merge_case(Path(tmp), ref, rng)
            if found:
                failures.append((what, found))
        for _ in range(report_cases):
            what, found = report_case(Path(tmp), rng)
            if found:
                failures.append((what, found))
    return merge_cases + report_cases, failures


def test_merge_and_report_take_hostile_names_edited_shards_and_options() -> None:
    run, failures = merge_report_campaign(MERGE_CASES, REPORT_CASES, seed=20261221)
    assert run == MERGE_CASES + REPORT_CASES
    assert not failures, "\n".join(f"{w}: {p}" for w, p in failures[:5])


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="save failing cases here")
    ap.add_argument("--controller", action="store_true", help="run the controller campaign (generated code)")
    ap.add_argument("--merge-report", action="store_true", help="run the merge and report campaign (cases each)")
    args = ap.parse_args()
    if args.merge_report:
        ran, failed = merge_report_campaign(args.cases, args.cases, args.seed)
        print(json.dumps({"cases": ran, "seed": args.seed, "failures": len(failed)}))
        for what, problems in failed:
            print(what, "|", "; ".join(problems)[:400])
        sys.exit(1 if failed else 0)
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
    counts, bad = (controller_campaign if args.controller else campaign)(args.cases, args.seed, args.keep)
    print(json.dumps({"cases": args.cases, "seed": args.seed, "codes": counts, "failures": len(bad)}))
    for b, _, p in bad:
        print(b, "|", "; ".join(p)[:400])
