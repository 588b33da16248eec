"""Decisions on numbers: exact for rationals, tolerant for the rest.

docs/method.md asks that boundaries (beta_1 = 0, rho = 0, positive definiteness) be
decided exactly when every input is rational and with a tolerance relative to
the scale of the data otherwise; free symbols leave a decision open (None).
This module owns that policy and the size bounds of the costly symbolic steps
(:func:`tree_size`, :func:`expandable`): no step here, or built on it, depends on
the wall clock, the thread or signals.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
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


def as_expr(x: sp.Expr | float | int) -> sp.Expr:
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
    x = as_expr(x)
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
    x = as_expr(x)
    if x.has(*_NOT_FINITE):
        raise ValueError(f"expected a finite real number, found {x}")
    if x.free_symbols:
        # sympy's assumption queries can take very long on large expressions: only small ones.
        if tree_size(x, MAX_ASSUME_NODES) > MAX_ASSUME_NODES:
            return None
        if x.is_positive:
            return 1
        if x.is_negative:
            return -1
        if x.is_zero:
            return 0
        return None
    if is_exact(x):
        return 1 if x.is_positive else (-1 if x.is_negative else 0)
    v = complex(sp.N(x, 30))
    if abs(v.imag) > REL_TOL * max(1.0, abs(v.real), scale):
        raise ValueError(f"expected a real number, found {v}")
    if abs(v.real) <= REL_TOL * max(scale, 1e-300):
        return 0
    return 1 if v.real > 0 else -1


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


# ---------------------------------------------------------------------------
# Size bounds of the costly symbolic steps
# ---------------------------------------------------------------------------
#
# docs/method.md, "Size bounds and the deadline": an exact step whose cost can explode
# (an assumption query, an expansion, a simplify, a cancel) runs only when its input is
# small enough, measured BEFORE the call by counting nodes of the expression tree (and,
# for an expansion, an upper estimate of the number of terms it produces).  The choice
# is then the same on every machine, in every thread and under every tracer; what is
# too large is left undecided (or shown as it is), never decided differently.  The one
# wall-clock limit is the deadline of a whole job (:mod:`idapbc_cli.base.deadline`), which
# ends as inconclusive.

#: Nodes of an expression on which sympy's assumption queries (``is_positive``) run.
MAX_ASSUME_NODES = 400
#: Nodes of an expression ``expand`` may take ...
MAX_EXPAND_NODES = 4000
#: ... and the most terms it may be estimated to produce (:func:`expansion_terms`).
MAX_EXPAND_TERMS = 20000
#: Nodes of an expression ``simplify`` may take.
MAX_SIMPLIFY_NODES = 600
#: Nodes of an expression ``cancel`` may take (normalising condition matrices).
MAX_CANCEL_NODES = 1500
#: Nodes of an expression factored for display (:func:`tidy`).
MAX_TIDY_NODES = 600
#: Nodes of the symbolic matrices (alpha_i, beta) of Finsler's test and of the exact bound.
MAX_SYMBOLIC_NODES = 3000
#: Dimension of the exact matrices (A_cl is 2n x 2n) on which exact algebra runs
#: (inverses, Berkowitz characteristic polynomials, Hurwitz minors, real roots) ...
MAX_EXACT_DIM = 16
#: ... and the most bits of all their rational entries together (numerators and
#: denominators).  Measured: the exact stability of a 16 x 16 matrix of 3800 bits
#: takes 1.6 s, of 12 x 12 with 8400 bits 7 s, 18 x 18 with 4900 bits 5 s.
MAX_EXACT_BITS = 4000


def tree_size(e: object, cap: int | None = None) -> int:
    """Number of nodes of the expression tree of ``e`` (counting stops above ``cap``).

    Deterministic and linear in the size of ``e``; a non-sympy value counts as 1.
    """
    if not isinstance(e, sp.Basic):
        return 1
    n = 0
    for _ in sp.preorder_traversal(e):
        n += 1
        if cap is not None and n > cap:
            break
    return n


def total_size(items: Iterable[object], cap: int | None = None) -> int:
    """:func:`tree_size` summed over expressions and the entries of matrices (stops above ``cap``)."""
    n = 0
    for item in items:
        for e in item if isinstance(item, sp.MatrixBase) else (item,):
            n += tree_size(e, None if cap is None else cap - n + 1)
            if cap is not None and n > cap:
                return n
    return n


def within_size(limit: int, items: Iterable[object], fn: Callable[[], T], default: T) -> T:
    """``fn()`` when ``items`` (expressions, matrices) have at most ``limit`` nodes in all, else ``default``.

    The size is measured before the call, so the choice is the same on every machine.
    """
    if total_size(items, limit) > limit:
        return default
    return fn()


def expansion_terms(e: sp.Expr, cap: int = MAX_EXPAND_TERMS) -> int:
    """An upper estimate of the number of terms of ``sp.expand(e)``, saturating above ``cap``.

    A sum has at most the sum of its terms' counts, a product at most the product,
    ``b**k`` (k a positive integer) at most ``C(t + k - 1, k)`` for a base of t
    terms; any other node (a function, a negative or symbolic power) counts its
    arguments' terms once (``expand`` recurses into them) and gives one term.
    """
    def est(x: sp.Basic) -> int:
        if x.is_Atom:
            return 1
        if x.is_Add:
            return min(cap + 1, sum(est(a) for a in x.args))
        if x.is_Mul:
            out = 1
            for a in x.args:
                out = min(cap + 1, out * est(a))
            return out
        if x.is_Pow and x.exp.is_Integer and x.exp > 0:
            t, k = est(x.base), int(x.exp)
            if t == 1:
                return 1
            if k > cap:
                return cap + 1
            return min(cap + 1, math.comb(t + k - 1, k))
        inner = sum(est(a) for a in x.args)
        return 1 if inner <= cap else cap + 1

    if not isinstance(e, sp.Basic):
        return 1
    return est(e)


def expandable(e: sp.Expr) -> bool:
    """Whether ``sp.expand(e)`` is within the size bounds (:data:`MAX_EXPAND_NODES`, ...)."""
    return tree_size(e, MAX_EXPAND_NODES) <= MAX_EXPAND_NODES and expansion_terms(e) <= MAX_EXPAND_TERMS


def rational_bits(items: Iterable[object]) -> int:
    """Bits of the numerators and denominators of the rational entries of ``items``.

    Other entries count by their number of nodes times 64.
    """
    n = 0
    for item in items:
        for e in item if isinstance(item, sp.MatrixBase) else (item,):
            if isinstance(e, sp.Rational):
                n += int(e.p).bit_length() + int(e.q).bit_length()
            else:
                n += 64 * tree_size(e, MAX_EXACT_BITS)
    return n


def exact_algebra_ok(dim: int, items: Iterable[object]) -> bool:
    """Whether exact algebra on matrices of size ``dim`` with entries ``items`` is within the bounds.

    :data:`MAX_EXACT_DIM` and :data:`MAX_EXACT_BITS`, decided before the call.
    """
    return dim <= MAX_EXACT_DIM and rational_bits(items) <= MAX_EXACT_BITS


def tidy(e: sp.Expr) -> sp.Expr:
    """Factor a symbolic expression for display when it has at most :data:`MAX_TIDY_NODES` nodes."""
    if not e.free_symbols or tree_size(e, MAX_TIDY_NODES) > MAX_TIDY_NODES or not expandable(e):
        return e
    try:
        return sp.factor(sp.cancel(e))
    except (sp.PolynomialError, RecursionError):
        return e


def to_numpy(Mx: sp.Matrix) -> np.ndarray:
    """A grounded sympy matrix as a float array (entries evaluated at 30 digits first)."""
    vals = np.array(Mx.evalf(30).tolist(), dtype=complex).reshape(Mx.shape)
    # A value :func:`defect` accepts as real may carry an imaginary part within REL_TOL
    # (y**(1/10**20) for a negative y); its real part is the value.
    if np.any(np.abs(vals.imag) > REL_TOL * np.maximum(1.0, np.abs(vals.real))):
        raise ValueError("matrix entry is not real")
    return np.ascontiguousarray(vals.real)
