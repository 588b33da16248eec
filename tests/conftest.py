"""Shared pytest configuration.

Hypothesis runs derandomized: each test draws from a fixed seed derived from its name, so
a CI run is reproducible and a failure seen once is seen again. The "ci" profile
(derandomize=True, 100 examples unless a test asks for its own number, no per-example
deadline since the 2-core CI machine is shared) is loaded when CI is set and by default.
Set HYPOTHESIS_PROFILE=dev for random exploration while hunting bugs locally.

Every JSON document the CLI prints in a test is validated against its schema:
``typer.testing.CliRunner.invoke`` is wrapped for the whole session.  After each
call, stdout is parsed; when it is a JSON document (or an array of them) whose
``schema`` key names one of the shipped schemas, it is validated with
``jsonschema`` (draft 2020-12), and a violation fails the test that ran the
command.  Files named by ``-o``/``--output`` are validated the same way, which
covers ``sweep --format json -o FILE`` and ``merge -o FILE``.  So coverage grows
with the suite: a new test of a JSON output is checked against the schema
without asking for it.  The counts are printed at the end of the run.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
from hypothesis import settings
from jsonschema import Draft202012Validator, FormatChecker
from typer.testing import CliRunner, Result

from idapbc_cli.output.schema import SCHEMAS, load_schema

settings.register_profile("ci", derandomize=True, max_examples=100, deadline=None, database=None)
settings.register_profile("dev", derandomize=False, max_examples=100, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

VALIDATORS = {
    sid: Draft202012Validator(load_schema(sid), format_checker=FormatChecker()) for sid in SCHEMAS
}
#: Documents validated in this session, by schema id.
VALIDATED: Counter[str] = Counter()


def schema_of(doc: Any) -> str | None:
    """The schema id a document (or an array of documents) claims, if any."""
    items = doc if isinstance(doc, list) else [doc]
    ids = {d.get("schema") for d in items if isinstance(d, dict)}
    if len(ids) != 1 or not items or not all(isinstance(d, dict) for d in items):
        return None
    sid = ids.pop()
    return sid if isinstance(sid, str) else None


def validate_document(doc: Any, where: str = "document") -> str | None:
    """Validate ``doc`` against the schema it names; return that schema id (None: no known schema).

    Raises
    ------
    AssertionError
        Listing every violation with its JSON path.
    """
    sid = schema_of(doc)
    if sid is None or sid not in VALIDATORS:
        return None
    errors = sorted(VALIDATORS[sid].iter_errors(doc), key=lambda e: list(e.absolute_path))
    if errors:
        lines = [f"{where} violates {sid}:"]
        leaves = [leaf for e in errors for leaf in _leaves(e)]
        for e in leaves[:20]:
            path = "/".join(str(p) for p in e.absolute_path) or "(root)"
            lines.append(f"  at {path}: {e.message[:200]}")
        raise AssertionError("\n".join(lines))
    VALIDATED[sid] += 1
    return sid


def _leaves(error: Any) -> list[Any]:
    """The innermost errors under ``oneOf``/``anyOf`` branches (where the document went wrong)."""
    if not error.context:
        return [error]
    return [leaf for sub in error.context for leaf in _leaves(sub)]


def _validate_text(text: str, where: str) -> None:
    text = text.strip()
    if not text.startswith(("{", "[")):
        return
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        return
    validate_document(doc, where)


def _outputs(args: Sequence[Any]) -> list[Path]:
    out = []
    items = [str(a) for a in args]
    for k, a in enumerate(items[:-1]):
        if a in ("-o", "--output"):
            out.append(Path(items[k + 1]))
    return out


_original_invoke = CliRunner.invoke


def _invoke(self: CliRunner, app: Any, args: Any = None, *rest: Any, **kwargs: Any) -> Result:
    result = _original_invoke(self, app, args, *rest, **kwargs)
    argv = [args] if isinstance(args, str) else list(args or [])
    _validate_text(result.stdout, f"stdout of idapbc {' '.join(map(str, argv))}")
    for path in _outputs(argv):
        if not path.is_file():
            continue
        with path.open(encoding="utf-8", errors="replace") as fh:
            if fh.read(1) not in ("{", "["):
                continue  # csv, markdown: not JSON
        _validate_text(path.read_text(encoding="utf-8", errors="replace"), str(path))
    return result


CliRunner.invoke = _invoke  # type: ignore[method-assign]


#: tests/test_parity.py: how many points were compared in full, and how many only on what
#: floats can decide (the sweep not more permissive than check), by law.
PARITY: Counter[str] = Counter()


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """How many JSON documents were validated against each schema; the parity test's counts."""
    if VALIDATED:
        counts = ", ".join(f"{sid} {n}" for sid, n in sorted(VALIDATED.items()))
        terminalreporter.write_line(f"JSON documents validated against their schemas: {counts}")
    if PARITY:
        counts = ", ".join(f"{k} {n}" for k, n in sorted(PARITY.items()))
        terminalreporter.write_line(f"parity points (check vs sweep): {counts}")


@pytest.fixture
def validated() -> Counter[str]:
    """The session's counter of validated documents (tests compare it before and after)."""
    return VALIDATED
