"""How a message names an argument: the command line's option or the Python API's keyword.

This module owns the one rule that turns the name of an argument into the words
of a message.  The analysis is shared by ``idapbc`` and ``import idapbc_cli as ip``;
its messages name the thing the user gave, so they take a :class:`Naming`:
:data:`CLI` names options (``--k-max 1``, ``--set``), :data:`API` names keywords
(``k_max=1``, ``set``).  An option is the keyword with ``-`` for ``_`` after
``--``, except where the two differ (:data:`OPTIONS`: the API's ``gains`` is the
repeatable ``--gain``).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["API", "CLI", "OPTIONS", "Naming"]

#: API keyword -> command-line option, where the option is not ``--`` + the keyword with ``-`` for ``_``.
OPTIONS = {"gains": "--gain"}


@dataclass(frozen=True)
class Naming:
    """The words for arguments in messages.

    Attributes
    ----------
    cli : bool
        Name command-line options (``--k-max``) rather than API keywords (``k_max``).
    """

    cli: bool = False

    def __call__(self, keyword: str) -> str:
        """The argument alone: ``--k-max`` or ``k_max``."""
        if not self.cli:
            return keyword
        return OPTIONS.get(keyword, "--" + keyword.replace("_", "-"))

    def value(self, keyword: str, value: object) -> str:
        """The argument with its value: ``--k-max 1`` or ``k_max=1``."""
        return f"{self(keyword)} {value}" if self.cli else f"{keyword}={value}"


#: Messages of the command line: options.
CLI = Naming(cli=True)
#: Messages of the Python API: keywords.
API = Naming(cli=False)
