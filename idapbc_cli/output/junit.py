"""JUnit XML for CI test-result views: pure renderers from results to XML text.

This module owns the ``--junit FILE`` output of ``check``, ``validate`` and
``sweep``.  GitHub (through test-report actions), GitLab and Jenkins show a
JUnit file as a list of test cases, so each unit a reviewer cares about is one
``<testcase>``:

* ``check`` and ``validate``: one test case per system file.  A fail verdict
  (or a failed model check) is a ``<failure>`` whose message is the reason,
  an inconclusive one is ``<skipped>`` with the reason, and a file that is
  invalid input is an ``<error>`` carrying the ``FILE:LINE:COL: message``
  lines.
* ``sweep``: one test case per point that falls short of ``--require``, up to
  the points the sweep keeps (:data:`idapbc_cli.sweeps.writers.SHOWN_FAILURES`), then
  one summary case that fails with the count of all short points; without
  ``--require`` only the summary case, which passes.

The text is deterministic (no timestamps, no durations), so it can be pinned
by tests.  Characters XML 1.0 cannot carry are dropped.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..analysis.check import CheckResult, Verdict
from ..analysis.model_checks import Check, CheckStatus
from ..base.errors import IdapbcError, display_path

if TYPE_CHECKING:
    from ..sweeps.run import SweepOutcome

__all__ = [
    "Case",
    "Invalid",
    "Validated",
    "check_junit",
    "invalid",
    "render",
    "sweep_junit",
    "validate_junit",
]

_XML_BAD = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


@dataclass(frozen=True)
class Invalid:
    """A file (or a run) that was invalid input: its path and the formatted problems."""

    path: str
    problems: tuple[str, ...]


def invalid(path: str, exc: IdapbcError) -> Invalid:
    """The :class:`Invalid` entry of an error, its problems as ``FILE:LINE:COL: message``."""
    return Invalid(path, tuple(p.format() for p in exc.problems))


@dataclass(frozen=True)
class Validated:
    """What ``validate`` found for one file."""

    system: str
    path: str
    checks: tuple[Check, ...]


@dataclass(frozen=True)
class Case:
    """One ``<testcase>``.

    ``outcome`` is ``pass``, ``failure``, ``skipped`` or ``error``; ``message``
    is the one-line reason (the ``message`` attribute) and ``text`` the longer
    body of the outcome element; ``output`` goes to ``<system-out>``.
    """

    classname: str
    name: str
    outcome: str = "pass"
    message: str = ""
    kind: str = ""
    text: str = ""
    output: str = ""


@dataclass(frozen=True)
class Suite:
    """One ``<testsuite>`` of cases."""

    name: str
    cases: tuple[Case, ...] = field(default_factory=tuple)


def _clean(text: str) -> str:
    """Text XML 1.0 can hold: characters it forbids dropped, lone surrogates (a file name
    that is not UTF-8) shown as ``\\xNN`` as everywhere else (:func:`~idapbc_cli.base.errors.display_path`)."""
    return _XML_BAD.sub("", _SURROGATE.sub(lambda m: display_path(m[0]), text))


_SURROGATE = re.compile("[\ud800-\udfff]")


def render(suite: Suite) -> str:
    """The JUnit XML text of one suite (inside ``<testsuites>``).

    Parameters
    ----------
    suite
        The suite and its cases, in order.

    Returns
    -------
    str
        ``<?xml ...?>`` and the document, indented, ending in a newline.
    """
    counts = {
        "tests": len(suite.cases),
        "failures": sum(c.outcome == "failure" for c in suite.cases),
        "errors": sum(c.outcome == "error" for c in suite.cases),
        "skipped": sum(c.outcome == "skipped" for c in suite.cases),
    }
    attrs = {k: str(v) for k, v in counts.items()}
    root = ET.Element("testsuites", {"name": _clean(suite.name), **attrs})
    ts = ET.SubElement(root, "testsuite", {"name": _clean(suite.name), **attrs})
    for c in suite.cases:
        tc = ET.SubElement(ts, "testcase", {"classname": _clean(c.classname), "name": _clean(c.name)})
        if c.outcome != "pass":
            el = ET.SubElement(tc, c.outcome, {"message": _clean(c.message)})
            if c.kind:
                el.set("type", _clean(c.kind))
            if c.text:
                el.text = _clean(c.text)
        if c.output:
            ET.SubElement(tc, "system-out").text = _clean(c.output)
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _error_case(classname: str, item: Invalid) -> Case:
    first = item.problems[0] if item.problems else "invalid input"
    return Case(classname, item.path, "error", first, "invalid-input", "\n".join(item.problems))


def check_junit(items: Sequence[CheckResult | Invalid]) -> str:
    """JUnit XML of ``idapbc check``: one test case per file.

    pass: a passing case; fail: ``<failure type="fail">`` with the reason;
    inconclusive: ``<skipped>`` with the reason; invalid input: ``<error>``.
    The case body names the system, the verdict, the bounds and the warnings.
    """
    cases: list[Case] = []
    for it in items:
        if isinstance(it, Invalid):
            cases.append(_error_case("idapbc.check", it))
            continue
        lines = [f"system {it.system}: verdict {it.verdict.value} (exit code {it.exit_code})", it.reason]
        if it.bounds:
            lines.append("admissible: " + "; ".join(b.describe(g) for g, b in it.bounds.items()))
        lines += [f"warning {w.code}: {w.message}" for w in it.warnings]
        body = "\n".join(lines)
        if it.verdict is Verdict.FAIL:
            cases.append(Case("idapbc.check", it.path, "failure", it.reason, "fail", body))
        elif it.verdict is Verdict.INCONCLUSIVE:
            cases.append(Case("idapbc.check", it.path, "skipped", f"inconclusive: {it.reason}", "", body))
        else:
            cases.append(Case("idapbc.check", it.path, output=body))
    return render(Suite("idapbc check", tuple(cases)))


def validate_junit(items: Sequence[Validated | Invalid]) -> str:
    """JUnit XML of ``idapbc validate``: one test case per file.

    A failed model check: ``<failure type="model-check">`` whose message names
    the failed checks with their details; an undecided one (and none failed):
    ``<skipped>``; invalid input: ``<error>``.
    """
    cases: list[Case] = []
    for it in items:
        if isinstance(it, Invalid):
            cases.append(_error_case("idapbc.validate", it))
            continue
        body = "\n".join(f"{c.status.value} {c.id}: {c.detail}" for c in it.checks)
        failed = [c for c in it.checks if c.status is CheckStatus.FAIL]
        undecided = [c for c in it.checks if c.status is CheckStatus.UNDECIDED]
        if failed:
            msg = "; ".join(f"{c.id}: {c.detail}" for c in failed)
            cases.append(Case("idapbc.validate", it.path, "failure", msg, "model-check", body))
        elif undecided:
            msg = "undecided: " + "; ".join(f"{c.id}: {c.detail}" for c in undecided)
            cases.append(Case("idapbc.validate", it.path, "skipped", msg, "", body))
        else:
            cases.append(Case("idapbc.validate", it.path, output=body))
    return render(Suite("idapbc validate", tuple(cases)))


def sweep_junit(
    path: str,
    outcome: SweepOutcome | None,
    require: str | None,
    *,
    error: Invalid | None = None,
) -> str:
    """JUnit XML of ``idapbc sweep``.

    Parameters
    ----------
    path
        The system file swept (the class name of the cases).
    outcome
        The :class:`~idapbc_cli.sweeps.run.SweepOutcome`, or None when the sweep was
        invalid input (then ``error`` says why).
    require
        The ``--require`` value (``feasible``/``pass``) or None.
    error
        Invalid input: the run is one ``<error>`` case.

    Returns
    -------
    str
        A suite named ``idapbc sweep PATH`` (class name ``idapbc.sweep``) with
        one case per short point the outcome kept (named ``point INDEX``,
        message :meth:`~idapbc_cli.sweeps.writers.Failure.describe`), then the
        summary case ``summary``: a failure with the count of every short
        point (also those beyond the kept ones) when there are any.
    """
    classname = "idapbc.sweep"  # dots only: Jenkins reads a class name as a package path
    title = f"idapbc sweep {path}"
    if outcome is None:
        assert error is not None
        return render(Suite(title, (_error_case(classname, error),)))
    from ..sweeps.writers import summary_line

    summary = summary_line(outcome.summary)
    cases: list[Case] = []
    shown = outcome.failures
    count: int = outcome.failure_count
    for f in shown:
        cases.append(Case(classname, f"point {f.index}", "failure", f.describe(), f"require-{require}"))
    if require is None:
        cases.append(Case(classname, "summary", output=f"{summary}\nno --require: no point can fail"))
    elif count:
        more = f"; the first {len(shown)} are listed as test cases" if count > len(shown) else ""
        msg = f"--require {require}: {count} of {outcome.evaluated} point(s) fall short{more}"
        cases.append(Case(classname, "summary", "failure", msg, f"require-{require}", summary))
    else:
        ok = f"--require {require}: all {outcome.evaluated} point(s) meet it\n{summary}"
        cases.append(Case(classname, "summary", output=ok))
    return render(Suite(title, tuple(cases)))
