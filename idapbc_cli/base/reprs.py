"""The short ``repr`` of a result: ``Name(key=value, ...)`` in at most 200 characters.

This module owns how the results a notebook shows (``CheckResult``, the correction
analysis, LMI results, the controller's, ``SweepResult``) write their ``repr``:
the figures that say what was found (verdict, reason, case, bound, largest real
part), never the matrices and spectra a dataclass's own repr would spell out.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from enum import Enum

__all__ = ["MAX_REPR", "short_repr"]

#: The longest repr a result may have.
MAX_REPR = 200
#: Text values (a reason sentence) are cut to this many characters.
MAX_TEXT = 60


def _value(value: object) -> str:
    if isinstance(value, Enum):
        return str(value.value)
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    if isinstance(value, str):
        return repr(value if len(value) <= MAX_TEXT else value[: MAX_TEXT - 3] + "...")
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, tuple):
        return "(" + ", ".join(_value(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_value(v)}" for k, v in value.items()) + "}"
    text = str(value)  # a sympy number or expression: cut as text is
    return text if len(text) <= MAX_TEXT else text[: MAX_TEXT - 3] + "..."


def short_repr(name: str, fields: Iterable[tuple[str, object]], lead: object = None) -> str:
    """``name(lead, key=value, ...)``, the fields whose value is None left out, at most :data:`MAX_REPR` characters.

    Parameters
    ----------
    name
        The class name.
    fields
        ``(key, value)`` pairs in the order shown: enums as their values, floats to
        six significant figures, text quoted.
    lead
        A first, unnamed value (the system's name), or None.

    Returns
    -------
    str
        The repr; when it would be longer than :data:`MAX_REPR`, the fields that do
        not fit are dropped and ``...`` closes it.
    """
    parts = [] if lead is None else [_value(lead)]
    parts += [f"{k}={_value(v)}" for k, v in fields if v is not None]
    text = f"{name}({', '.join(parts)})"
    if len(text) <= MAX_REPR:
        return text
    kept: list[str] = []
    for part in parts:
        if len(f"{name}({', '.join([*kept, part])}, ...)") > MAX_REPR:
            break
        kept.append(part)
    if not kept:  # one field longer than the whole budget: cut it
        return f"{name}({parts[0]}"[: MAX_REPR - 4] + "...)"
    return f"{name}({', '.join(kept)}, ...)"
