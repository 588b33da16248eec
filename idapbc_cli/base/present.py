"""How a result prints, without the result importing its renderer.

Results live in the lower layers (analysis, sweeps, design); their renderers live
in :mod:`idapbc_cli.output`, above them.  A result's ``__str__`` and
``_repr_markdown_`` call :func:`text` and :func:`markdown`, two
:func:`functools.singledispatch` functions that the output layer extends with
``text.register(CheckResult)(check_text)`` when it is imported.  The API
(:mod:`idapbc_cli.api`) and the CLI import the output layer, so a result that
reached the user through either prints with its full report; a result made by a
lower module alone, with the output layer never imported, prints its ``repr``.
"""

from __future__ import annotations

from functools import singledispatch
from typing import Any

__all__ = ["markdown", "text"]


@singledispatch
def text(obj: Any) -> str:
    """The text report of ``obj`` (its ``repr`` until the output layer registers one)."""
    return repr(obj)


@singledispatch
def markdown(obj: Any) -> str:
    """The markdown of ``obj`` for Jupyter (a code span of its ``repr`` until one is registered)."""
    return f"`{repr(obj)}`"
