"""Decisions on numbers: exact for rationals, tolerant for the rest.

docs/method.md asks that boundaries (beta_1 = 0, rho = 0, positive definiteness) be
decided exactly when every input is rational and with a tolerance relative to
the scale of the data otherwise; free symbols leave a decision open (None).
This module owns that policy and nothing else.
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import numpy as np
import sympy as sp

T = TypeVar("T")

# ---------------------------------------------------------------------------

#: Relative tolerance for sign decisions on inexact (irrational) numbers.
REL_TOL = 1e-12


def is_exact(x: sp.Expr) -> bool:
    """True when ``x`` is a rational number (so decisions on it are exact)."""
    return bool(getattr(x, "is_Rational", False))


_NOT_FINITE = (sp.zoo, sp.oo, sp.S.NegativeInfinity, sp.nan)


def _as_expr(x: sp.Expr | float | int) -> sp.Expr:
    """A sympy number for a Python number; sympy objects pass through (no text is parsed)."""
    if isinstance(x, sp.Basic):
        return x
    return sp.Integer(x) if isinstance(x, int) else sp.Float(x)


def defect(x: sp.Expr) -> str | None:
    """Why ``x`` is not a finite real number, or None when it is one (or may be one).

    Returns ``"infinite"`` (``zoo``, ``oo``), ``"undefined"`` (``nan``) or
    ``"not real"`` (a nonzero imaginary part beyond :data:`REL_TOL` relative to
    the real part); None for finite real numbers and for expressions with free
    symbols (other than ``zoo`` or ``nan`` in them: no assumption queries, which
    can take very long).
    """
    x = _as_expr(x)
    if x.has(sp.nan):
        return "undefined"
    if x.has(*_NOT_FINITE):
        return "infinite"
    if x.free_symbols or is_exact(x):
        return None
    try:
        v = complex(sp.N(x, 30))
    except (TypeError, ValueError):
        return "undefined"
    if v != v or abs(v) == float("inf"):
        return "infinite"
    if abs(v.imag) > REL_TOL * max(1.0, abs(v.real)):
        return "not real"
    return None


def sign_of(x: sp.Expr, scale: float = 1.0) -> int | None:
    """The sign of a number: exact for rationals, else with a relative tolerance.

    Returns 0 when ``|x| <= REL_TOL * scale`` for inexact values, ``None`` when
    ``x`` still contains free symbols and sympy cannot decide.

    Raises
    ------
    ValueError
        When ``x`` is a number that is not finite and real (see :func:`defect`).
    """
    x = _as_expr(x)
    if x.has(*_NOT_FINITE):
        raise ValueError(f"expected a finite real number, found {x}")
    if x.free_symbols:
        # sympy's assumption queries can take very long on large expressions.
        with time_budget(0.25) as enforced:
            try:
                if x.is_positive:
                    return 1
                if x.is_negative:
                    return -1
                if x.is_zero:
                    return 0
            except TimeoutError:
                pass
            del enforced
        return None
    if is_exact(x):
        return 1 if x.is_positive else (-1 if x.is_negative else 0)
    v = complex(sp.N(x, 30))
    if abs(v.imag) > REL_TOL * max(1.0, abs(v.real), scale):
        raise ValueError(f"expected a real number, found {v}")
    if abs(v.real) <= REL_TOL * max(scale, 1e-300):
        return 0
    return 1 if v.real > 0 else -1


def fmt_num(x: sp.Expr | float, digits: int = 6) -> str:
    """Short text for a number: exact rationals as ``p/q``, others to ``digits`` s.f.

    Values that are not finite print as sympy writes them (``zoo``, ``nan``),
    complex ones as ``a+bi``.
    """
    if isinstance(x, sp.Basic):
        if x.is_Integer:
            return str(x)
        if x.is_Rational and len(str(x)) <= 12:
            return str(x)
        if x.free_symbols or x.has(*_NOT_FINITE):
            return str(x)
        try:
            v = complex(sp.N(x, 20))
        except (TypeError, ValueError):
            return str(x)
        if v.imag != 0:
            return f"{v.real:.{digits}g}{v.imag:+.{digits}g}i"
        x = v.real
    return f"{float(x):.{digits}g}"


def fmt_compact(x: float, digits: int = 6) -> str:
    """``digits`` significant figures with a compact exponent (``1e6``, not ``1e+06``)."""
    s = f"{x:.{digits}g}"
    if "e" in s:
        mant, exp = s.split("e")
        s = f"{mant}e{int(exp)}"
    return s


def eigenvalues_at(Mx: sp.Matrix) -> list[float]:
    """Eigenvalues (ascending) of a grounded symmetric matrix, as floats.

    Raises
    ------
    ValueError
        When an entry is not a finite real number (check with :func:`defect` first).
    """
    for e in Mx:
        why = defect(e)
        if why is not None or e.free_symbols:
            raise ValueError(f"matrix entry {e} is {why or 'not a number'}")
    A = to_numpy(Mx)
    return [float(x) for x in np.linalg.eigvalsh((A + A.T) / 2)]


def positive_definite(Mx: sp.Matrix) -> bool | None:
    """Decide ``Mx > 0`` for a grounded symmetric matrix.

    Exact (Sylvester's leading minors) when every entry is rational; numeric
    eigenvalues with a relative tolerance otherwise; None when free symbols
    keep it undecided.
    """
    if any(e.free_symbols for e in Mx):
        signs = [sign_of(Mx[:k, :k].det()) for k in range(1, Mx.shape[0] + 1)]
        if all(s == 1 for s in signs):
            return True
        if any(s is not None and s <= 0 for s in signs[:1]):
            return False
        return None
    if all(is_exact(e) for e in Mx):
        return all(Mx[:k, :k].det() > 0 for k in range(1, Mx.shape[0] + 1))
    ev = eigenvalues_at(Mx)
    scale = max(abs(x) for x in ev) or 1.0
    return ev[0] > REL_TOL * scale


#: Deadlines (time.monotonic) of the time budgets running now, outermost first.
_DEADLINES: list[float] = []
#: Whether the SIGALRM handler of :func:`time_budget` raises (False while disarming).
_ARMED: list[bool] = [False]
#: After the first interrupt the timer repeats at this interval, so that a
#: ``TimeoutError`` swallowed by a broad ``except`` inside sympy is raised again.
_REPEAT = 0.05


def _on_alarm(signum: int, frame: object) -> None:
    if _ARMED[0]:
        raise TimeoutError


def _arm(deadline: float) -> None:
    _ARMED[0] = True
    signal.setitimer(signal.ITIMER_REAL, max(deadline - time.monotonic(), 1e-4), _REPEAT)


def _disarm() -> None:
    while True:
        try:
            _ARMED[0] = False
            signal.setitimer(signal.ITIMER_REAL, 0)
            return
        except TimeoutError:  # fired between the two statements: disarm again
            continue


@contextmanager
def time_budget(seconds: float) -> Iterator[bool]:
    """Interrupt the body with ``TimeoutError`` after ``seconds`` (main thread only).

    Yields whether the budget is enforced; off the main thread it is not, and
    callers should then skip expensive symbolic work.  After it first fires the
    timer repeats every 50 ms until the body ends, so that a ``TimeoutError``
    swallowed inside sympy does not turn the budget into a hang.  Budgets nest:
    an inner budget ends no later than the one around it, and when the inner
    one ends the outer one's timer runs on, or, when its time is up too, the
    exit raises ``TimeoutError`` for it.
    This is the one SIGALRM timer of the package (``invariants.bounded`` is
    built on it).

    Parameters
    ----------
    seconds
        The budget of the body.

    Yields
    ------
    bool
        Whether the budget is enforced.
    """
    if threading.current_thread() is not threading.main_thread() or not hasattr(
        signal, "setitimer"
    ):
        yield False
        return
    outer = _DEADLINES[-1] if _DEADLINES else None
    deadline = time.monotonic() + seconds
    if outer is not None:
        deadline = min(deadline, outer)
        old = None
    else:
        old = signal.signal(signal.SIGALRM, _on_alarm)
    _DEADLINES.append(deadline)
    try:
        _arm(deadline)
        yield True
    finally:
        _disarm()
        _DEADLINES.pop()
        if outer is None:
            signal.signal(signal.SIGALRM, old)
        elif time.monotonic() >= outer:
            raise TimeoutError  # the outer budget is spent too: it ends now, not one tick later
        else:
            _arm(outer)


def budget_spent() -> bool:
    """Whether the innermost running :func:`time_budget` has run out of time.

    A step that caught a ``TimeoutError`` asks this to tell the end of an
    enclosing budget (to be passed on) from the end of its own.
    """
    return bool(_DEADLINES) and time.monotonic() >= _DEADLINES[-1]


def tidy(e: sp.Expr, budget: float = 0.5) -> sp.Expr:
    """Factor a symbolic expression for display within ``budget`` seconds, else leave it."""
    if not e.free_symbols:
        return e
    with time_budget(budget) as enforced:
        if not enforced:
            return e
        try:
            return sp.factor(sp.cancel(e))
        except TimeoutError:
            return e


def within(seconds: float, fn: Callable[[], T], default: T) -> T:
    """``fn()`` if it finishes within ``seconds`` (main thread), else ``default``."""
    with time_budget(seconds) as enforced:
        if not enforced:
            return default
        try:
            return fn()
        except TimeoutError:
            return default


def to_numpy(Mx: sp.Matrix) -> np.ndarray:
    """A grounded sympy matrix as a float array (entries evaluated at 30 digits first)."""
    vals = np.array(Mx.evalf(30).tolist(), dtype=complex).reshape(Mx.shape)
    # A value :func:`defect` accepts as real may carry an imaginary part within REL_TOL
    # (y**(1/10**20) for a negative y); its real part is the value.
    if np.any(np.abs(vals.imag) > REL_TOL * np.maximum(1.0, np.abs(vals.real))):
        raise ValueError("matrix entry is not real")
    return np.ascontiguousarray(vals.real)
