"""Same input, same output: the answers of ``check`` do not depend on the clock or the thread.

Issue 18 found outcomes that changed with the setting: the ``pde`` check of the Pendubot
with a1 free passed normally and was undecided under coverage tracing; the cart-pole's
with b free passed in the main thread and was undecided in a worker thread.  The cause
was wall-clock budgets (SIGALRM, main thread only) choosing between answers.  They are
gone: the costly symbolic steps are bounded by size (decided before the call) and the
one wall-clock limit, the deadline of a job, ends only as inconclusive.

Here the JSON of ``check`` for every bundled system, and for the two symbolic runs
above, must be byte-identical in four settings: run normally (a subprocess of the
console entry point), through the API inside a ThreadPoolExecutor, under
``coverage run``, and with two busy-loop processes occupying the two cores.  The check
JSON carries no timing field (checked below), so nothing is removed before comparing.
Each subprocess has a timeout, so the file cannot hang.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import idapbc_cli as ip
from idapbc_cli.cli import exit_code
from idapbc_cli.output.render import check_dict, to_json

ROOT = Path(__file__).parent.parent
SYSTEMS = sorted((ROOT / "systems").glob("*.yaml"))
#: The symbolic runs of issue 18 (parameter left free), as (file, name).
SYMBOLIC = [(ROOT / "systems" / "pendubot.yaml", "a1"), (ROOT / "systems" / "cart_pole.yaml", "b")]
#: Seconds any one subprocess may take (it runs the whole list of files).
TIMEOUT = 900
ENTRY = "from idapbc_cli.cli import main; main()"


def _cli(args: list[str], prefix: list[str] | None = None) -> str:
    """stdout of ``idapbc ARGS`` in a fresh interpreter (exit code 0, 1 or 3)."""
    cmd = [*(prefix or [sys.executable, "-c", ENTRY]), *args]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, cwd=ROOT, check=False)
    assert r.returncode in (0, 1, 3), (cmd, r.returncode, r.stderr[-2000:])
    return r.stdout


def _runs(prefix: list[str] | None = None) -> list[str]:
    """The JSON documents of every bundled system and of the symbolic runs, as printed."""
    out = [_cli(["check", *map(str, SYSTEMS), "--json"], prefix)]
    out += [_cli(["check", str(f), "--set", f"{name}=null", "--json"], prefix) for f, name in SYMBOLIC]
    return out


def _api_runs() -> list[str]:
    """The same documents from the API, each call in a worker thread of a pool, printed as the CLI prints."""

    def one(path: Path, free: str | None) -> dict[str, object]:
        system = ip.load(path, set={free: None} if free else None)
        result = ip.check(system)
        return check_dict(result, exit_code=exit_code(result))

    jobs = [(f, None) for f in SYSTEMS] + [(f, n) for f, n in SYMBOLIC]
    with ThreadPoolExecutor(max_workers=2) as pool:
        docs = list(pool.map(lambda job: one(*job), jobs))
    k = len(SYSTEMS)
    return [to_json(docs[:k]) + "\n", *[to_json(d) + "\n" for d in docs[k:]]]


@pytest.fixture(scope="module")
def reference() -> list[str]:
    """The documents of a normal run (the other settings must print the same bytes)."""
    return _runs()


def test_the_reference_run_has_the_outcomes_of_issue_18(reference: list[str]) -> None:
    # The outcomes the issue saw change with the setting, in the normal run: the pde check
    # of the Pendubot with a1 free and of the cart-pole with b free pass (symbolically).
    for text in reference[1:]:
        doc = json.loads(text)
        pde = [c for c in doc["checks"] if c["id"] == "pde"]
        assert pde and all(c["status"] == "pass" for c in pde), pde
        assert "identically (symbolic)" in pde[0]["detail"]
    # No field of the check JSON is a timing: nothing to remove before comparing.
    keys: set[str] = set()

    def walk(o: object) -> None:
        if isinstance(o, dict):
            keys.update(o)
            for v in o.values():
                walk(v)
        elif isinstance(o, list):
            for v in o:
                walk(v)

    for text in reference:
        walk(json.loads(text))
    # The closed-loop figures (issue 19) are durations of the model, computed from eigenvalues, not clocks.
    model_time = {"time_constant", "plant_time_scale", "time_scale_source"}
    assert not [k for k in keys - model_time if re.search(r"time|elapsed|second|duration", k)], sorted(keys)


def test_the_api_in_worker_threads_gives_the_same_json(reference: list[str]) -> None:
    assert _api_runs() == reference


def test_coverage_tracing_gives_the_same_json(reference: list[str], tmp_path: Path) -> None:
    pytest.importorskip("coverage")
    script = tmp_path / "idapbc_entry.py"
    script.write_text(ENTRY + "\n")
    prefix = [sys.executable, "-m", "coverage", "run", f"--data-file={tmp_path / '.coverage'}", str(script)]
    assert _runs(prefix) == reference


def test_busy_cores_give_the_same_json(reference: list[str]) -> None:
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        assert _runs() == reference
    finally:
        for p in spinners:
            p.kill()  # by pid: the two processes started here
            p.wait()


# ----------------------------------------------------------------------------- the deadline


def test_a_deadline_ends_as_exit_3_naming_the_step(tmp_path: Path) -> None:
    # A deadline far below what the analysis of the VTOL takes (its model checks alone
    # evaluate residuals at 12 points at 30 digits): inconclusive, never pass or fail.
    f = ROOT / "systems" / "vtol.yaml"
    cmd = [sys.executable, "-c", ENTRY, "check", str(f), "--deadline", "0.05", "--json"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, cwd=tmp_path, check=False)
    assert r.returncode == 3, r.stderr
    m = re.fullmatch(rf"{re.escape(str(f))}: inconclusive: the deadline of 0\.05 s ran out during (.+)\n", r.stderr)
    assert m, r.stderr
    assert m.group(1) in {"start", "loading", "model checks", "condition matrices", "feasibility (Finsler)"}, m.group(1)
    doc = json.loads(r.stdout)
    detail = f"the deadline of 0.05 s ran out during {m.group(1)}"
    assert doc["verdict"] == "inconclusive"
    assert doc["reason"] == f"{detail} (raise it with --deadline, or deadline= in the API), so nothing is decided"
    assert doc["checks"] == [{"id": "deadline", "ok": None, "status": "undecided", "detail": detail}]
    # Every other command ends the same way (here controller, whose export has to check first).
    cmd = [sys.executable, "-c", ENTRY, "controller", str(f), "--deadline", "0.05"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, cwd=tmp_path, check=False)
    assert r.returncode == 3 and r.stdout == "", (r.stdout, r.stderr)
    assert r.stderr.startswith(f"{f}: inconclusive: the deadline of 0.05 s ran out during "), r.stderr


def test_table_ends_as_exit_3_when_a_files_deadline_runs_out(tmp_path: Path) -> None:
    # README, limits: each file of table has its own deadline, "then inconclusive (exit 3)".
    # The table is still printed (and --update still written), with the file's row
    # inconclusive; table exited 0 there, as if every design had been judged.
    f = ROOT / "systems" / "vtol.yaml"
    doc = tmp_path / "t.md"
    from idapbc_cli.output.render import TABLE_BEGIN, TABLE_END

    doc.write_text(f"x\n{TABLE_BEGIN}\n{TABLE_END}\n")
    for extra in ([], ["--update", str(doc)]):
        cmd = [sys.executable, "-c", ENTRY, "table", str(f), "--deadline", "0.05", *extra]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT, cwd=tmp_path, check=False)
        assert r.returncode == 3, (r.stdout, r.stderr)
        assert r.stderr.startswith(f"{f}: inconclusive: the deadline of 0.05 s ran out during "), r.stderr
    assert "**inconclusive**" in doc.read_text()


def test_the_api_deadline_gives_an_inconclusive_result() -> None:
    system = ip.load(ROOT / "systems" / "vtol.yaml")
    res = ip.check(system, deadline=0.05)
    assert res.verdict.value == "inconclusive" and res.reason_code == "out-of-time"
    assert res.checks[0].id == "deadline" and res.checks[0].detail.startswith("the deadline of 0.05 s ran out during ")
    with pytest.raises(ip.DeadlineExpired) as info:
        ip.controller(system, deadline=0.05)
    assert exit_code(info.value) == 3 and info.value.seconds == 0.05
    with pytest.raises(ip.IdapbcError, match=r"deadline= -1: expected a number of seconds > 0"):
        ip.check(system, deadline=-1)
    # Loading is a call of the API too (it resolves every value exactly): the same deadline.
    with pytest.raises(ip.DeadlineExpired) as info:
        ip.load(ROOT / "systems" / "vtol.yaml", deadline=0.001)
    assert exit_code(info.value) == 3 and info.value.seconds == 0.001
    with pytest.raises(ip.IdapbcError, match=r"deadline= -1: expected a number of seconds > 0"):
        ip.load(ROOT / "systems" / "vtol.yaml", deadline=-1)
    assert ip.load(ROOT / "systems" / "vtol.yaml", deadline=None).name == system.name


def _answer_then_hold_the_pipe() -> int:
    """A job that answers at once, but leaves a grandchild holding the worker's pipe for 2 s.

    So the worker's end of the pipe closes 2 s after the answer: the parent must not wait
    for it under the deadline.
    """
    import os
    import time

    if os.fork() == 0:
        time.sleep(2.0)
        os._exit(0)
    return 42


def test_a_job_that_answered_is_not_also_expired() -> None:
    # The fuzz campaign of invariants (--deadline 0.05) met an internal error "too many values
    # to unpack (expected 1)": the job's answer had come, and while the parent waited for the
    # worker's end of the pipe the deadline passed, so one job got two outcomes (its value and
    # DeadlineExpired).  The grandchild makes that wait 2 s long, far beyond the 0.5 s deadline.
    from idapbc_cli.base.deadline import run, run_each

    assert run(_answer_then_hold_the_pipe, 0.5) == 42
    outcomes = list(run_each([_answer_then_hold_the_pipe, _answer_then_hold_the_pipe], 0.5))
    assert [o.get() for o in outcomes] == [42, 42]


def test_errors_raised_in_the_worker_come_back_unchanged(tmp_path: Path) -> None:
    # A located input error (SpecError, several problems) and a usage error, raised in the
    # worker, print the same lines and exit codes as without a worker (--deadline 0).
    bad = tmp_path / "bad.yaml"
    bad.write_text((ROOT / "systems" / "pendubot.yaml").read_text().replace("coordinates:", "coordinate:"))
    for args in (["check", str(bad)], ["validate", str(bad)], ["controller", str(bad)],
                 ["check", str(ROOT / "systems" / "pendubot.yaml"), "--gain", "nope=1"]):
        with_worker = subprocess.run([sys.executable, "-c", ENTRY, *args], capture_output=True, text=True,
                                     timeout=TIMEOUT, check=False)
        inline = subprocess.run([sys.executable, "-c", ENTRY, *args, "--deadline", "0"], capture_output=True,
                                text=True, timeout=TIMEOUT, check=False)
        assert with_worker.returncode == inline.returncode == 2, (args, with_worker.stderr)
        assert with_worker.stderr == inline.stderr and with_worker.stderr.strip(), args
        assert with_worker.stdout == inline.stdout


# ----------------------------------------------------------------------------- no signals


def test_the_library_uses_no_signal() -> None:
    # Issue 18: "library code uses no signals".  No module imports signal or names
    # setitimer / SIGALRM (the worker of the deadline is ended by Process.kill).
    for path in sorted((ROOT / "idapbc_cli").glob("*.py")):
        text = path.read_text()
        tree = ast.parse(text)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                assert all(a.name.split(".")[0] != "signal" for a in node.names), path
            if isinstance(node, ast.ImportFrom):
                assert (node.module or "").split(".")[0] != "signal", path
        assert not re.search(r"setitimer|SIGALRM|signal\.", text), path


def test_invariants_are_derived_the_same_in_a_worker_thread(tmp_path: Path) -> None:
    # Issue 18: run_invariants on the Pendubot found the invariant in the main thread and
    # not in a worker thread (no timer could be enforced there, so nothing was run).
    from idapbc_cli.design.invariants import invariants_dict, run_invariants

    text = (ROOT / "systems" / "pendubot.yaml").read_text()
    lines = [line for line in text.splitlines(keepends=True) if not line.startswith(("invariants:", "  - {expr"))]
    f = tmp_path / "pendubot.yaml"
    f.write_text("".join(lines))
    main = run_invariants(f)
    with ThreadPoolExecutor(max_workers=1) as pool:
        threaded = pool.submit(run_invariants, f).result()
    assert main.status.value == "found" and exit_code(main) == 0
    assert to_json(invariants_dict(threaded, exit_code=exit_code(threaded))) == to_json(invariants_dict(main, exit_code=0))


def test_the_expansion_estimate_bounds_the_terms_of_expand() -> None:
    # The estimate decides, before the call, whether expand runs; it must never be below
    # what expand produces (docs/method.md, "Size bounds and the deadline").
    import sympy as sp

    from idapbc_cli.base.exact import MAX_EXPAND_TERMS, expandable, expansion_terms

    x, y, z = sp.symbols("x y z")
    # (x + y + 1)**3: the monomials of degree <= 3 in two variables, C(3 + 2, 2) = 10.
    assert expansion_terms((x + y + 1) ** 3) == 10 == len(sp.Add.make_args(sp.expand((x + y + 1) ** 3)))
    for e in [(x + y) * (x - y), (x + 1) ** 5 * (y + 2) ** 2, sp.sin(x + y) * (x + z) ** 4, (x * y + z) ** 6 - x]:
        assert expansion_terms(e) >= len(sp.Add.make_args(sp.expand(e))), e
    # tests/test_robustness.py's (q1+q2+1)**64 (q1-q2+2)**64: C(66, 2)^2 = 4.6 million terms.
    big = (x + y + 1) ** 64 * (x - y + 2) ** 64
    assert expansion_terms(big) > MAX_EXPAND_TERMS and not expandable(big)


def _sleeps() -> int:
    import time

    time.sleep(60)  # far beyond the deadline below: killed, not waited for
    return 0


def _fails() -> int:
    from idapbc_cli.base.errors import Position, Problem, SpecError

    raise SpecError([Problem("first", Position("f.yaml", 2, 3)), Problem("second", Position("f.yaml", 4, 1))])


def test_one_worker_runs_the_jobs_and_a_killed_job_leaves_the_others() -> None:
    import os

    from idapbc_cli.base.deadline import DeadlineExpired, run_each
    from idapbc_cli.base.errors import SpecError

    outcomes = list(run_each([os.getpid, os.getpid, _sleeps, _fails, os.getpid], 1.0))
    pids = [outcomes[0].get(), outcomes[1].get(), outcomes[4].get()]
    # the first two jobs share one worker; after the kill a new one runs the rest
    assert pids[0] == pids[1] != os.getpid() and pids[2] not in (pids[0], os.getpid())
    with pytest.raises(DeadlineExpired, match=r"^the deadline of 1 s ran out during start$"):
        outcomes[2].get()
    with pytest.raises(SpecError) as info:
        outcomes[3].get()
    assert [p.format() for p in info.value.problems] == ["f.yaml:2:3: first", "f.yaml:4:1: second"]
    assert exit_code(info.value) == 2
