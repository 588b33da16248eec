"""Text of the named undamped modes of a marginal linearization (a pure function).

One rendering for check's text, the correction's lines, the report, Jupyter and
``ip.linearize``'s text (docs/method.md, "Marginal modes"); the modes are
:class:`idapbc_cli.analysis.modes.MarginalMode`'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

__all__ = ["modes_lines"]


def modes_lines(modes: Sequence[Any], lead: str = "  ") -> list[str]:
    """``undamped mode: 0 +- 3.132i (3.132 rad/s), moves z (1); Kv cannot reach it (...)``, one per mode."""
    return [f"{lead}undamped mode: {m.describe()}" for m in modes]
