"""The commands' lines on stderr: what fell short, what was merged, what was refused.

This module owns the text of the short reports the commands print beside their
output (``sweep`` and ``merge`` under ``--require``, ``merge``'s count and its
unchecked shards, ``controller``'s refusal of a failing law).  They are pure
functions from a result to lines; the CLI prints them.  It imports only
:mod:`idapbc_cli.base` so that a command pays nothing at start-up for it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..base.fmt import fmt_num

__all__ = ["export_refusal_lines", "gains_at", "merge_lines", "require_lines"]


def gains_at(gains: Mapping[str, float]) -> str:
    """``k1 = 2, k2 = 4.5`` (6 significant figures): the gains a law was exported or simulated at."""
    return ", ".join(f"{k} = {fmt_num(float(v))}" for k, v in gains.items())


def require_lines(require: str, failure_count: int, failures: Iterable[object]) -> list[str]:
    """``--require R: N point(s) fall short; the first K:`` and one indented line per point.

    Parameters
    ----------
    require
        The requirement (``feasible`` or ``pass``).
    failure_count
        How many points fall short (no lines when none).
    failures
        The first of them: texts, or objects with a ``describe()`` (a sweep's ``Failure``).
    """
    if not failure_count:
        return []
    shown = [f if isinstance(f, str) else f.describe() for f in failures]  # type: ignore[attr-defined]
    return [f"--require {require}: {failure_count} point(s) fall short; the first {len(shown)}:", *("  " + s for s in shown)]


def merge_lines(outcome: Any, output: Path | None, require: str | None) -> list[str]:
    """What ``merge`` says on stderr: the shards it could not check, the rows merged, and
    the points short of ``--require`` (:class:`idapbc_cli.sweeps.merge.MergeOutcome`)."""
    lines: list[str] = []
    if outcome.unchecked:
        lines.append(
            f"merge: not checked: {', '.join(outcome.unchecked)} had no sidecar (--allow-missing-meta): the shards'"
            " identity, row counts and digests were not checked" + (", and the output has no sidecar" if output else "")
        )
    lines.append(f"merged {outcome.rows} rows from {outcome.files} file(s)" + (f" into {output}" if output else ""))
    return lines + require_lines(str(require), outcome.failure_count, outcome.failures)


def export_refusal_lines(file: Path, gains: Mapping[str, float], summary: str, *, allow_fail: bool) -> Sequence[str]:
    """``controller``'s lines for a law whose verdict is fail: the refusal and how to
    override it, or (with ``--allow-fail``) the warning that it is exported anyway."""
    at = gains_at(gains)
    if not allow_fail:
        return [f"{file}: refusing to export the law at {at}: its verdict is fail: {summary}", "give --allow-fail to export it anyway"]
    return [f"{file}: warning: exporting the law at {at} although its verdict is fail (--allow-fail)"]
