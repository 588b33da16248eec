"""The gains k_i of V_dh (7): the one parser of ``NAME=VALUE`` pairs and gain values.

This module owns how every command reads gains: ``NAME=VALUE`` pairs, gain
values as expressions of the parameters (parsed safely, never evaluated), the
names they may take, that every gain or none is given, and that each gain is
positive (docs/method.md, "Setting": V_dh = sum_i k_i/2 (z_i - z_i*)^2 with
k_i > 0).  ``check``, ``simulate``, ``report``, ``sweep`` (``--gain``, swept
gains of ``--grid`` and ``--points``) and the Python API all go through it.

Messages name the place the gains came from with ``label`` (for the CLI the
option, e.g. ``--gain``; for the API the keyword); the core adds no option of
its own.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping, Sequence

import numpy as np
import sympy as sp

from ..base.errors import ExpressionError, Position, UsageError
from ..base.exact import sign_of
from .system import System

__all__ = [
    "check_positive",
    "damping_matrix",
    "damping_option",
    "parse_assignments",
    "parse_numbers",
    "resolve_gains",
    "with_damping",
]

#: Why a gain must be positive, in every message that refuses one.
POSITIVE = "the gains k_i of V_dh (7) must be positive"


def parse_assignments(items: Iterable[str], label: str = "--gain") -> dict[str, str]:
    """Parse ``NAME=VALUE`` pairs (values stay expression text).

    Raises
    ------
    UsageError
        For an item without ``=`` or with an empty name or value.
    """
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"{label} {item!r}: expected NAME=VALUE")
        k, v = item.split("=", 1)
        k, v = k.strip(), v.strip()
        if not k or not v:
            raise UsageError(f"{label} {item!r}: expected NAME=VALUE")
        out[k] = v
    return out


#: A ``,`` that starts another ``NAME=`` pair (``q1=0.1,q2=0.2``); a ``,`` inside a value (``atan2(1, 2)``) does not.
_NEXT_PAIR = re.compile(r",(?=\s*[A-Za-z_][A-Za-z0-9_]*\s*=)")


def parse_numbers(
    items: Iterable[str],
    valid: Sequence[str],
    label: str,
    system: System | None = None,
) -> dict[str, float]:
    """Parse ``NAME=VALUE`` pairs of numbers for the names ``valid`` (e.g. an initial state).

    Each item may hold several pairs split by ``,`` (``q1=0.1,q2=0.2``).  A value is
    a decimal (scientific notation allowed, read exactly) or an expression of the
    system's parameters (parsed safely, never evaluated; ``pi/4``), and must be a
    finite real number.

    Parameters
    ----------
    items
        The texts, e.g. the ``--q0`` options.
    valid
        The names a pair may set (e.g. the coordinates).
    label
        Where the pairs came from, for messages (``--q0``; for the API its keyword).
    system
        The parameters an expression may name, with their values (None: numbers only).

    Returns
    -------
    dict of str to float

    Raises
    ------
    UsageError
        For a pair without ``=`` or an unknown name (naming the valid ones).
    ExpressionError
        For a value that is not a finite real number, located in the option:
        ``<LABEL NAME>:1:COL``.
    """
    from fractions import Fraction

    from . import expr as expr_mod

    names: dict[str, sp.Expr] = {} if system is None else {str(s): s for s in system.params}
    values = {} if system is None else system.param_values
    out: dict[str, float] = {}
    for item in items:
        for part in _NEXT_PAIR.split(item):
            if "=" not in part:
                raise UsageError(f"{label} {part!r}: expected NAME=VALUE (names: {', '.join(valid)})")
            k, v = part.split("=", 1)
            k = k.strip()
            if k not in valid:
                raise UsageError(f"{label} {k}: unknown name '{k}' (valid: {', '.join(valid)})")
            lead = len(v) - len(v.lstrip())
            text = v.strip()
            where = Position(f"<{label} {k}>", 1, 1 + lead)
            if not text:
                raise ExpressionError(f"{k}: expected a number, found nothing", where)
            if _DECIMAL.match(text):
                value: sp.Expr = sp.Rational(Fraction(text).numerator, Fraction(text).denominator)
            else:
                try:
                    value = expr_mod.parse_expression(text, names, exact_decimals=True).xreplace(values)
                except ExpressionError as exc:
                    raise ExpressionError(f"{k}: {exc.message}", Position(where.file, 1, where.col + exc.col_offset)) from None
            if value.free_symbols:
                free = ", ".join(sorted(map(str, value.free_symbols)))
                raise ExpressionError(f"{k}: expected a number, found {text} (free: {free})", where)
            try:
                number = complex(sp.N(value, 30))
            except (TypeError, ValueError, OverflowError):
                number = complex("nan")
            if number.imag != 0 or not math.isfinite(number.real):
                raise ExpressionError(f"{k}: expected a finite real number, found {text}", where)
            out[k] = number.real
    return out


def resolve_gains(
    system: System,
    given: Mapping[str, str | sp.Expr | float],
    *,
    label: str = "--gain",
    swept: Iterable[str] = (),
    ground: bool = True,
) -> dict[str, sp.Expr] | None:
    """The gains of a check: the file's ``gains:`` overridden by ``given``.

    Parameters
    ----------
    system
        The built system (its gain names and parameters).
    given
        Gain name -> expression text (parsed with the parameters as names; exact
        decimals), or a number / sympy number (API).
    label
        Where ``given`` came from, for messages (``--gain``, ``gains=``).
    swept
        Gains that take their values elsewhere (a sweep's grid): they count as
        given, and a file value for them is dropped.
    ground
        Substitute the parameter values (a sweep keeps swept parameters symbolic).

    Returns
    -------
    dict or None
        Gain name -> value (numbers, or expressions of free parameters), without
        the swept gains; None when no gain is given at all.

    Raises
    ------
    UsageError
        An unknown gain, some gains given but not all, or a numeric gain <= 0.
    """
    from . import expr as expr_mod

    swept = tuple(swept)
    gains: dict[str, sp.Expr] = dict(system.gains or {})
    origin = {k: f"{system.spec.path}: gains" for k in gains}
    names = {str(s): s for s in system.params}
    for k, value in given.items():
        if k not in system.gain_names:
            raise UsageError(
                f"{label} {k}: unknown gain '{k}' (gains of {system.name}: {', '.join(system.gain_names)})"
            )
        origin[k] = label
        if isinstance(value, str):
            try:
                gains[k] = expr_mod.parse_expression(value, names, exact_decimals=True)
            except ExpressionError as exc:  # located in the option, as --set is: <--gain k>:1:COL
                lead = len(value) - len(value.lstrip())
                pos = Position(f"<{label} {k}>", 1, 1 + lead + exc.col_offset)
                raise ExpressionError(f"gain '{k}': {exc.message}", pos) from None
        elif isinstance(value, sp.Expr):
            from .fromsympy import admissible

            admissible(value, f"{label} {k}")
            gains[k] = value
        elif isinstance(value, bool) or not isinstance(value, int | float):
            raise UsageError(f"{label} {k}: expected a number or a sympy expression, got {type(value).__name__}")
        elif isinstance(value, float) and not math.isfinite(value):
            raise UsageError(f"{label} {k}: expected a finite number, got {value!r}")
        else:
            gains[k] = sp.Integer(value) if isinstance(value, int) else sp.Float(value)
    for g in swept:
        gains.pop(g, None)
    if not gains and not swept:
        return None
    missing = [g for g in system.gain_names if g not in gains and g not in swept]
    if missing:
        have = sorted([*gains, *swept])
        raise UsageError(
            f"gains given for {', '.join(have)} but not for {', '.join(missing)};"
            " give every gain or none"
        )
    out = {k: v.xreplace(system.param_values) for k, v in gains.items()} if ground else gains
    from .system import MAX_GAIN

    for k, val in out.items():
        grounded = val if ground else val.xreplace(system.param_values)
        if not grounded.free_symbols and sign_of(grounded) != 1:
            raise UsageError(f"{origin[k]} {k}: gain {k} = {grounded}: {POSITIVE}")
        if not grounded.free_symbols and not abs(grounded) <= MAX_GAIN:
            raise UsageError(f"{origin[k]} {k}: gain {k} = {grounded} is out of range (the limit is {MAX_GAIN:.0e})")
    return out


def damping_option(kv: float | None, m: int, label: str = "--kv") -> np.ndarray | None:
    """The damping ``Kv = KV * I`` (m x m) of a scalar option, or None when not given.

    ``Kv`` is a gain of the law like the k_i: it must be positive (``Kv`` positive
    definite) and within the range of the gains (``MAX_GAIN``), so that the law and
    its linearization stay within doubles.

    Raises
    ------
    UsageError
        For a non-finite, non-positive or out-of-range value (naming ``label``).
    """
    from .system import MAX_GAIN

    if kv is None:
        return None
    if not np.isfinite(kv):
        raise UsageError(f"{label} {kv}: expected a finite number")
    if not kv > 0:
        raise UsageError(f"{label} {kv}: expected a positive number (Kv = KV * I must be positive definite)")
    if kv > MAX_GAIN:
        raise UsageError(f"{label} {kv}: out of range (the limit is {MAX_GAIN:.0e}, as for the gains)")
    return kv * np.eye(m)


def check_positive(name: str, values: np.ndarray, where: str) -> None:
    """Refuse gain values that are not positive (or not numbers).

    Parameters
    ----------
    name
        The gain.
    values
        Its values at some points.
    where
        Where they came from, e.g. ``--grid k=-5:5:11`` (starts the message).

    Raises
    ------
    UsageError
        When some value is <= 0 or NaN.
    """
    v = np.asarray(values, dtype=float)
    bad = ~(v > 0)
    if bad.any():
        first = float(v[np.flatnonzero(bad)[0]])
        raise UsageError(f"{where}: gain {name} = {first:.6g} at some points: {POSITIVE}")


#: A plain decimal number, optionally in scientific notation (read exactly with ``fractions``).
_DECIMAL = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")

#: The one syntax of a damping matrix on the command line: rows split by ``;``, entries by ``,``.
KV_SYNTAX = "a number (Kv = KV * I) or the rows of Kv, entries split by ',' and rows by ';' (e.g. 2,0;0,3)"


def _kv_entries(value: object, label: str, names: Mapping[str, sp.Expr]) -> list[list[sp.Expr]]:
    """The rows of a ``--kv`` / ``kv=`` value, each entry an exact sympy number (text parsed safely)."""
    from . import expr as expr_mod

    def entry(x: object) -> sp.Expr:
        if isinstance(x, str):
            text = x.strip()
            if not text:
                raise UsageError(f"{label}: expected {KV_SYNTAX}, found an empty entry")
            if text.lower().lstrip("+-") in ("nan", "inf", "infinity"):
                raise UsageError(f"{label}: expected finite numbers, found {text}")
            if _DECIMAL.match(text):
                # A decimal literal, scientific notation included (1e-3): its exact value, no float rounding.
                from fractions import Fraction

                fr = Fraction(text)
                return sp.Rational(fr.numerator, fr.denominator)
            try:
                return expr_mod.parse_expression(text, names, exact_decimals=True)
            except ExpressionError as exc:
                raise UsageError(f"{label}: entry {text!r}: {exc.message}") from None
        if isinstance(x, sp.Expr):
            return x
        if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
            raise UsageError(f"{label}: expected numbers, found {type(x).__name__}")
        if not math.isfinite(float(x)):
            raise UsageError(f"{label}: expected finite numbers, found {x!r}")
        return sp.Integer(int(x)) if isinstance(x, int | np.integer) else sp.Rational(float(x))

    if isinstance(value, str):
        rows = [r for r in value.split(";")]
        return [[entry(x) for x in r.split(",")] for r in rows]
    if isinstance(value, sp.MatrixBase):
        return [[entry(value[i, j]) for j in range(value.cols)] for i in range(value.rows)]
    if isinstance(value, np.ndarray | list | tuple):
        arr = np.asarray(value, dtype=object)
        if arr.ndim == 0:
            return [[entry(arr.item())]]
        if arr.ndim == 1:
            if arr.size != 1:
                raise UsageError(f"{label}: expected a number or a square matrix, found a vector of {arr.size}")
            return [[entry(arr[0])]]
        if arr.ndim != 2:
            raise UsageError(f"{label}: expected a number or a square matrix, found an array of {arr.ndim} dimensions")
        return [[entry(x) for x in row] for row in arr.tolist()]
    return [[entry(value)]]


def damping_matrix(system: System, value: object, label: str = "--kv") -> sp.Matrix:
    """The damping gain ``Kv`` of ``--kv`` / ``kv=``, exact and validated.

    Parameters
    ----------
    system
        The built system (its m, and the parameters an entry may name).
    value
        Text in :data:`KV_SYNTAX` (each entry parsed with the expression parser, decimals
        exact; never evaluated), a number (``Kv = value * I``), a nested list, a numpy
        array or a sympy matrix.
    label
        Where ``value`` came from (``--kv``, ``kv=``), for messages.

    Returns
    -------
    sympy.Matrix, m x m
        Symmetric positive definite, every entry a finite number of magnitude at most
        :data:`idapbc_cli.model.MAX_GAIN`.

    Raises
    ------
    UsageError
        Naming ``label``, what was expected and what was found: a malformed or
        non-numeric entry, a wrong shape, a non-symmetric or not positive definite
        matrix (with its eigenvalues), or an entry out of range.
    """
    from ..base.exact import eigenvalues_at, positive_definite
    from ..base.fmt import fmt_num, fmt_short
    from .system import MAX_GAIN

    names = {str(s): s for s in system.params}
    rows = _kv_entries(value, label, names)
    m = system.m
    if any(len(r) != len(rows[0]) for r in rows):
        raise UsageError(f"{label}: the rows have different lengths ({', '.join(str(len(r)) for r in rows)}); expected {KV_SYNTAX}")
    if len(rows) == 1 and len(rows[0]) == 1:
        Kv = sp.eye(m) * rows[0][0]
    else:
        Kv = sp.Matrix(rows)
    Kv = Kv.xreplace(system.param_values)
    if Kv.shape != (m, m):
        raise UsageError(f"{label}: Kv must be {m} x {m} ({system.name} has m = {m} inputs), found {Kv.rows} x {Kv.cols}")
    for e in Kv:
        if e.free_symbols:
            raise UsageError(f"{label}: Kv entries must be numbers, found {e} (free: {', '.join(sorted(map(str, e.free_symbols)))})")
        try:
            v = complex(sp.N(e, 30))
        except (TypeError, ValueError, OverflowError):
            v = complex("nan")
        if v.imag != 0 or not math.isfinite(v.real):
            raise UsageError(f"{label}: Kv entries must be finite real numbers, found {fmt_short(e)}")
        if abs(v.real) > MAX_GAIN:
            raise UsageError(f"{label}: Kv entry {fmt_num(v.real, 10)} is out of range (the limit is {MAX_GAIN:.0e}, as for the gains)")
    if any(sp.simplify(Kv[i, j] - Kv[j, i]) != 0 for i in range(m) for j in range(i + 1, m)):
        raise UsageError(f"{label}: Kv is not symmetric: Kv = {_kv_text(Kv)}")
    if not positive_definite(Kv):
        ev = ", ".join(fmt_num(x, 4) for x in eigenvalues_at(Kv))
        raise UsageError(f"{label}: Kv is not positive definite: eigenvalues {ev}")
    return sp.Matrix(Kv)


def _kv_text(Kv: sp.Matrix) -> str:
    return ";".join(",".join(str(e) for e in Kv.row(i)) for i in range(Kv.rows))


def with_damping(system: System, value: object, label: str = "--kv") -> System:
    """``system`` with its ``Kv`` replaced by :func:`damping_matrix` (unchanged when ``value`` is None)."""
    if value is None:
        return system
    import dataclasses

    return dataclasses.replace(system, Kv=damping_matrix(system, value, label))
