"""The result of ``ip.sweep``: the columns of ``idapbc sweep`` as a small read-only table.

This module owns :class:`SweepResult`: named numpy columns (``result["k"]``,
``result.columns``), the number of points (``len(result)``), iteration over the
rows as dicts, conversion to pandas or polars when those are installed, and the
short ``repr`` and the few-row markdown and HTML tables a notebook shows.  It
computes nothing: :func:`idapbc_cli.api.sweep` fills it.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.errors import UsageError
from ..base.fmt import md_cell

__all__ = ["ColumnError", "SweepResult"]

#: Rows shown by the markdown and HTML views.
SHOWN_ROWS = 5


class ColumnError(UsageError, KeyError):
    """``result[name]`` for a name that is not a column (a :class:`KeyError` too, as a mapping's)."""

    def __str__(self) -> str:
        return self.message


def _cell(value: Any) -> str:
    """A value of a row as text for the tables (floats to 6 significant figures)."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        return f"{value:.6g}"
    return str(value)


def _md(value: Any) -> str:
    """:func:`_cell` for a markdown table: text escaped (it may come from a file), numbers as they are."""
    return md_cell(value) if isinstance(value, str) else _cell(value)


@dataclass(frozen=True, repr=False, eq=False)
class SweepResult:
    """The points of a sweep, one named column per output of ``idapbc sweep``.

    Attributes
    ----------
    system
        The system's name.
    data
        Column name -> read-only numpy array, in the order of ``idapbc sweep``'s
        CSV (``index``, the swept names, ``verdict``, ``reason``, ``feasible``, ...):
        floats (NaN where missing), integers, or objects (text, and True/False/None
        for the yes/no columns).

    Notes
    -----
    ``result["k"]`` is a column, ``result.columns`` their names, ``len(result)``
    the number of points; iterating yields each row as a dict ``{column: value}``
    of Python values (:meth:`rows`).  :meth:`to_pandas` and :meth:`to_polars` give
    a data frame.
    """

    system: str
    data: Mapping[str, np.ndarray]
    #: The yes/no columns (True/False/None objects), typed as nullable booleans in data frames.
    flags: frozenset[str] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        for arr in self.data.values():
            arr.setflags(write=False)

    @property
    def columns(self) -> tuple[str, ...]:
        """The column names, in the CSV's order."""
        return tuple(self.data)

    def __len__(self) -> int:
        return len(next(iter(self.data.values()))) if self.data else 0

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[name]
        except (KeyError, TypeError):
            raise ColumnError(
                f"result[{name!r}]: expected a column name ({', '.join(self.columns)}), got {name!r}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self.data

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return self.rows()

    def rows(self) -> Iterator[dict[str, Any]]:
        """Each point as a dict ``{column: value}`` of Python values (float, int, str, bool or None)."""
        cols = [(name, arr.tolist()) for name, arr in self.data.items()]
        for i in range(len(self)):
            yield {name: values[i] for name, values in cols}

    def to_dict(self) -> dict[str, np.ndarray]:
        """The columns as a new dict of (writable) numpy arrays."""
        return {name: arr.copy() for name, arr in self.data.items()}

    def counts(self) -> dict[str, int]:
        """How many points got each verdict (``pass``, ``fail``, ``inconclusive``), in that order."""
        if "verdict" not in self.data:
            return {}
        values = self.data["verdict"].tolist()
        return {v: values.count(v) for v in ("pass", "fail", "inconclusive") if v in values}

    def to_pandas(self) -> Any:
        """A ``pandas.DataFrame`` of the columns (yes/no columns as the nullable ``boolean`` dtype).

        Raises
        ------
        UsageError
            When pandas is not installed.
        """
        try:
            import pandas as pd
        except ImportError:
            raise UsageError("to_pandas() needs pandas, which is not installed: pip install pandas") from None
        return pd.DataFrame(
            {name: pd.array(arr.tolist(), dtype="boolean") if name in self.flags else arr for name, arr in self.data.items()}
        )

    def to_polars(self) -> Any:
        """A ``polars.DataFrame`` of the columns (text as String, yes/no as Boolean with nulls; NaN stays NaN).

        Raises
        ------
        UsageError
            When polars is not installed.
        """
        try:
            import polars as pl
        except ImportError:
            raise UsageError("to_polars() needs polars, which is not installed: pip install polars") from None
        return pl.DataFrame(
            {
                name: pl.Series(name, arr.tolist(), dtype=pl.Boolean if name in self.flags else pl.String)
                if arr.dtype == object
                else arr
                for name, arr in self.data.items()
            }
        )

    def __repr__(self) -> str:
        counts = ", ".join(f"{v} {n}" for v, n in self.counts().items())
        head = f"SweepResult({self.system!r}, {len(self)} point{'' if len(self) == 1 else 's'}"
        tail = (f": {counts}" if counts else "") + ")"
        cols = list(self.columns)
        shown = ", ".join(cols)
        budget = 200 - len(head) - len(tail) - len(", columns [") - 1
        if len(shown) > budget:
            kept: list[str] = []
            for c in cols:
                more = f", ... {len(cols) - len(kept)} more"
                if len(", ".join([*kept, c])) + len(more) > budget:
                    shown = ", ".join(kept) + f", ... {len(cols) - len(kept)} more"
                    break
                kept.append(c)
        return f"{head}, columns [{shown}]{tail}"

    def _shown(self) -> tuple[list[dict[str, Any]], str]:
        rows = []
        for i, row in enumerate(self.rows()):
            if i == SHOWN_ROWS:
                break
            rows.append(row)
        total = f"{len(self)} point{'' if len(self) == 1 else 's'}"
        more = f"{total}; the first {len(rows)} shown." if len(self) > len(rows) else f"{total}."
        return rows, more

    def _repr_markdown_(self) -> str:
        rows, more = self._shown()
        out = [f"**Sweep of {md_cell(self.system)}**: {more}", ""]
        out.append("| " + " | ".join(md_cell(c) for c in self.columns) + " |")
        out.append("|" + "---|" * len(self.columns))
        out += ["| " + " | ".join(_md(row[c]) for c in self.columns) + " |" for row in rows]
        return "\n".join(out) + "\n"

    def _repr_html_(self) -> str:
        rows, more = self._shown()
        head = "".join(f"<th>{html.escape(c)}</th>" for c in self.columns)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(_cell(row[c]))}</td>" for c in self.columns) + "</tr>" for row in rows
        )
        return (
            f"<p><b>Sweep of {html.escape(self.system)}</b>: {html.escape(more)}</p>"
            f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
        )
