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
    byte is shown as ``\\xff`` instead.  Every other name is returned unchanged.

    Parameters
    ----------
    path
        A file name as Python got it (``os.fsdecode``).

    Returns
    -------
    str
    """
    text = os.fspath(path)
    if not _SURROGATES.search(text):
        return text
    return _SURROGATES.sub(
        lambda m: f"\\x{ord(m[0]) - 0xDC00:02x}" if m[0] >= "\udc80" and m[0] <= "\udcff" else f"\\u{ord(m[0]):04x}",
        text,
    )


_SURROGATES = re.compile("[\ud800-\udfff]")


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
    """Base class of every error idapbc reports to a user (exit code 2)."""

    exit_code = 2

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


class InternalError(Exception):
    """A bug in idapbc, not in the input: two methods disagree, or an invariant broke.

    Deliberately *not* an :class:`IdapbcError`, so that no handler of invalid input
    (exit code 2) swallows it; the CLI prints ``internal error: ... please report``
    and exits with code 4.
    """

    exit_code = 4

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message
