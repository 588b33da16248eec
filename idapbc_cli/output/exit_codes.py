"""The command line's exit codes: which code each outcome gets, and which of several wins.

This module owns the one mapping from what a command found to its exit code
(README and docs/cli.md, "Exit codes"): 0 pass, 1 fail, 2 invalid input,
3 inconclusive, 4 internal error, and the severity order that picks one code for
several files (invalid > fail > inconclusive > pass).  Exit codes are the CLI's
alone: library results carry none, and :mod:`idapbc_cli.cli` asks this module
(and hands :func:`exit_code` to the report, which shows it per file).

It imports no result module: an outcome is recognised by its class only when that
class's module is loaded already (an object cannot be an instance of a class that
was never imported), so asking costs a command no import at start-up.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable

from ..base.errors import IdapbcError, InternalError

__all__ = [
    "FAIL",
    "INCONCLUSIVE",
    "INTERNAL",
    "INTERRUPTED",
    "INVALID_INPUT",
    "PASS",
    "check_exit_code",
    "exit_code",
    "table_exit_code",
    "worst",
]

#: The exit codes (README and docs/cli.md, "Exit codes"); :func:`exit_code` decides which applies.
PASS, FAIL, INVALID_INPUT, INCONCLUSIVE, INTERNAL = 0, 1, 2, 3, 4

#: A run the user interrupted (Ctrl-C): the shell's 128 + SIGINT.
INTERRUPTED = 130

#: Severity order used when several files give several exit codes (higher wins; unknown codes above all).
SEVERITY = {PASS: 0, INCONCLUSIVE: 1, FAIL: 2, INVALID_INPUT: 3}

_PACKAGE = __package__.rsplit(".", 1)[0] if __package__ else "idapbc_cli"


def _instance(obj: object, module: str, name: str) -> bool:
    """``isinstance(obj, module.name)`` without importing ``module`` (not loaded: obj is none of its)."""
    loaded = sys.modules.get(f"{_PACKAGE}.{module}")
    return loaded is not None and isinstance(obj, getattr(loaded, name))


def exit_code(outcome: object) -> int:
    """The exit code of what a command found: the one mapping from results to exit codes.

    0 pass, 1 fail, 2 invalid input, 3 inconclusive, 4 internal error.  Library
    results carry no exit code; the commands ask this function.

    Parameters
    ----------
    outcome
        A check ``Verdict`` or ``CheckResult`` (pass 0, fail 1, inconclusive 3); the
        model checks of ``validate`` (a list of ``Check``: 1 when one fails, else 3 when
        one is undecided, else 0); a ``RawClassification`` (feasible 0, infeasible 1,
        undecided 3); an ``InvariantsResult`` (found 0, not integrable 1, otherwise 3,
        and 3 when found but ``-o`` could not be written); a ``SweepOutcome`` or
        ``MergeOutcome`` (1 when points fall short of ``--require``, else 0); a ``TuneResult``
        (tuned 0, no candidate passes check 1); an
        ``IdapbcError`` (2), ``DeadlineExpired`` (3) or ``InternalError`` (4).

    Returns
    -------
    int

    Raises
    ------
    InternalError
        For any other object (a command asked about something it cannot answer).
    """
    if isinstance(outcome, InternalError):
        return INTERNAL
    if isinstance(outcome, IdapbcError):
        return INVALID_INPUT
    if _instance(outcome, "base.deadline", "DeadlineExpired"):
        return INCONCLUSIVE
    if _instance(outcome, "analysis.check", "CheckResult"):
        outcome = outcome.verdict  # type: ignore[attr-defined]
    if _instance(outcome, "analysis.check", "Verdict"):
        return {"pass": PASS, "fail": FAIL, "inconclusive": INCONCLUSIVE}[outcome.value]  # type: ignore[attr-defined]
    if isinstance(outcome, list | tuple) and all(_instance(c, "analysis.model_checks", "Check") for c in outcome):
        statuses = {c.status.value for c in outcome}
        return FAIL if "fail" in statuses else INCONCLUSIVE if "undecided" in statuses else PASS
    if _instance(outcome, "analysis.classify", "RawClassification"):
        feasible = outcome.feasible  # type: ignore[attr-defined]
        return PASS if feasible else INCONCLUSIVE if feasible is None else FAIL
    if _instance(outcome, "design.invariants", "InvariantsResult"):
        status, write_error = outcome.status.value, outcome.write_error  # type: ignore[attr-defined]
        if status == "found":
            return INCONCLUSIVE if write_error is not None else PASS
        return FAIL if status == "not-integrable" else INCONCLUSIVE
    if _instance(outcome, "sweeps.run", "SweepOutcome") or _instance(outcome, "sweeps.merge", "MergeOutcome"):
        return FAIL if outcome.failure_count else PASS  # type: ignore[attr-defined]
    if _instance(outcome, "design.tune", "TuneResult"):
        return PASS if outcome.status.value == "tuned" else FAIL  # type: ignore[attr-defined]
    raise InternalError(f"no exit code for a {type(outcome).__name__}")


def check_exit_code(result: object, *, require_robust: bool = False) -> int:
    """``check``'s exit code for one result: its verdict's, or 1 under ``--require-robust``
    when the nominal verdict passes but the robust verdict over the box fails."""
    code = exit_code(result)
    if require_robust and code == PASS and getattr(result, "robust_passed", None) is False:
        return FAIL
    return code


def table_exit_code(results: Iterable[object]) -> int:
    """``table``'s exit code: 3 when a file's deadline ran out (an honest inconclusive, as in
    ``check``), else 0; the table itself shows every verdict."""
    from ..analysis.verdict import Reason

    out_of_time = Reason.OUT_OF_TIME.value
    return INCONCLUSIVE if any(getattr(r, "reason_code", None) == out_of_time for r in results) else PASS


def worst(codes: Iterable[int]) -> int:
    """The most severe exit code: invalid (2) > fail (1) > inconclusive (3) > pass (0)."""
    return max(codes, key=lambda c: SEVERITY.get(c, 4), default=PASS)
