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

import json
import os
import random
import re
import select
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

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
    path = json.loads(line)
    r = runner.invoke(app, ["check", path])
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

    def run(self, path: str) -> dict[str, object] | None:
        """The answer for ``path``, or None when it did not come within :data:`HANG_GUARD`."""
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


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="save failing cases here")
    args = ap.parse_args()
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
    counts, bad = campaign(args.cases, args.seed, args.keep)
    print(json.dumps({"cases": args.cases, "seed": args.seed, "codes": counts, "failures": len(bad)}))
    for b, _, p in bad:
        print(b, "|", "; ".join(p)[:400])
