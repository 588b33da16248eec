"""The one error hierarchy of idapbc.

Every error a user can cause derives from :class:`IdapbcError`; the CLI catches
that base class in one place and turns it into ``FILE:LINE:COL: message`` lines
and exit code 2.  Results that are merely unfavourable (an infeasible LMI, an
unstable linearization) are *not* errors: they are statuses in result objects.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass


def display_path(path: str | os.PathLike[str]) -> str:
    """A file name as text any UTF-8 output can hold: the one place that says how.

    A name that is not UTF-8 (``p\\xff.yaml`` on a POSIX system) reaches Python with
    lone surrogates, which no report, JUnit file or terminal can encode; each such
    byte is shown as ``\\xff`` instead.  Control characters (a newline would split a
    ``FILE:LINE:COL`` line) and bidirectional overrides are shown as ``\\xNN`` /
    ``\\uNNNN`` too.  Every other name is returned unchanged.

    Parameters
    ----------
    path
        A file name as Python got it (``os.fsdecode``).

    Returns
    -------
    str
    """
    text = os.fspath(path)
    if not _UNSHOWN.search(text):
        return text
    return _UNSHOWN.sub(_escape, text)


def _escape(m: re.Match[str]) -> str:
    c = m[0]
    if "\udc80" <= c <= "\udcff":  # a byte that is not UTF-8 (surrogateescape)
        return f"\\x{ord(c) - 0xDC00:02x}"
    return f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}"


#: Characters a file name is not shown with: surrogates (no UTF-8 output holds them), control
#: characters (a newline would split a ``FILE:LINE:COL`` line) and bidirectional overrides.
_UNSHOWN = re.compile("[\ud800-\udfff\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


@dataclass(frozen=True)
class Position:
    """A place in a source file; ``line`` and ``col`` are 1-based."""

    file: str
    line: int
    col: int

    def shifted(self, col_offset: int) -> Position:
        """Return the position ``col_offset`` characters further along the line."""
        return Position(self.file, self.line, self.col + col_offset)

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


@dataclass(frozen=True)
class Problem:
    """One located problem in an input file."""

    message: str
    position: Position | None = None

    def format(self) -> str:
        """Render as ``FILE:LINE:COL: message`` (or just the message)."""
        if self.position is None:
            return self.message
        return f"{self.position}: {self.message}"

    def as_dict(self) -> dict[str, object]:
        """JSON form: ``{file, line, col, message}``."""
        p = self.position
        return {
            "file": p.file if p else None,
            "line": p.line if p else None,
            "col": p.col if p else None,
            "message": self.message,
        }


class IdapbcError(Exception):
    """Base class of every error idapbc reports to a user (the command line's exit code 2)."""

    def __init__(self, message: str, position: Position | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.position = position

    @property
    def problems(self) -> list[Problem]:
        """The located problems this error stands for."""
        return [Problem(self.message, self.position)]


class ExpressionError(IdapbcError):
    """An expression string is malformed, too large or uses something not allowed.

    ``col_offset`` is the 0-based column inside the expression text, so the
    caller can add it to the position of the YAML scalar.
    """

    def __init__(
        self, message: str, position: Position | None = None, col_offset: int = 0
    ) -> None:
        super().__init__(message, position)
        self.col_offset = col_offset
        #: True when the value is merely undefined (division by zero, ``zoo``): the model
        #: checks report that at q_d; False for malformed input and broken limits.
        self.undefined = False


class SpecError(IdapbcError):
    """A system file is not a valid system description; may carry many problems."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        if not problems:
            raise ValueError("SpecError needs at least one problem")
        self._problems = list(problems)
        super().__init__(self._problems[0].message, self._problems[0].position)

    @property
    def problems(self) -> list[Problem]:
        return list(self._problems)

    def __str__(self) -> str:
        return "\n".join(p.format() for p in self._problems)


class UsageError(IdapbcError):
    """A command-line argument is invalid (bad ``--gain``, ``--grid``, ...)."""


class MissingPackageError(UsageError):
    """An optional package a call needs is not installed (the message names it and how to install it)."""


class InternalError(Exception):
    """A bug in idapbc, not in the input: two methods disagree, or an invariant broke.

    Deliberately *not* an :class:`IdapbcError`, so that no handler of invalid input
    (exit code 2) swallows it; the CLI prints ``internal error: ... please report``
    and exits with code 4.
    """

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message
