"""``idapbc invariants``: the invariants of the homogeneous PDE (6), derived.

This module owns the derivation of m functionally independent solutions z_i of
(6), ``Gamma(q) grad z = 0`` with ``Gamma = G_perp M_d M^-1`` ((n-m) x n), its
result type, its text and JSON renderers, and writing the completed system
file.  The methods are tried in order (docs/method.md, "Invariants of (6)"):

1. ``Gamma(q)`` has a constant row space (``Gamma = phi(q) Gamma_0`` when
   n - m = 1): the invariants are linear, from the null space of
   ``Gamma_0 = Gamma(q_d)``, exactly.
2. Reduction by one coordinate: with pivot coordinates P (n - m of them), the
   null space of ``Gamma`` is spanned by ``e_f + sum_p c_pf e_p``,
   ``c = -Gamma_P^-1 Gamma_F``.  When every ``c_pf`` depends on ``q_p`` alone,
   ``z_f = q_f + sum_p integral c_pf dq_p``.  For n - m = 1 this is
   ``z_i = q_i - integral Gamma_i/Gamma_j dq_j``.
3. n - m = 1 in general: first integrals of the characteristic system
   ``dq/ds = Gamma(q)^T``: coordinates with ``Gamma_i = 0``, and for pairs
   (i, j) whose ratio depends on q_i, q_j (and such coordinates) only, the
   ODE ``dq_i/dq_j = Gamma_i/Gamma_j`` solved by sympy's ``dsolve``.
4. Otherwise the Frobenius integrability of the distribution spanned by the
   rows of ``Gamma`` is reported, with the characteristic system that is left
   to solve ("no closed form found").

Every symbolic step runs only on inputs of bounded size (:func:`bounded`, decided
before the call, so the outcome is the same on every machine); results that are
no closed form (``RootSum``, unevaluated integrals, ``exp_polar``) are refused
before they are differentiated; what still takes too long is ended by the
deadline of the job (:mod:`idapbc_cli.base.deadline`) as inconclusive, exit 3.  Every candidate goes through the model
checks ``pde`` and ``invariant_gradient`` of :func:`idapbc_cli.model.system.run_checks`
before it is shown, and the gradients at q_d must have rank m.  Parameters
with values are substituted; free ones (``null``, ``--set a=null``) stay
symbols.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from itertools import combinations
from pathlib import Path
from typing import Any, TypeVar

import sympy as sp
from sympy.printing.str import StrPrinter

from ..analysis.model_checks import Check, CheckStatus, run_checks, sampled_residual
from ..base.deadline import step
from ..base.errors import ExpressionError, IdapbcError, Position, Problem, SpecError, UsageError
from ..base.exact import MAX_CANCEL_NODES, MAX_SIMPLIFY_NODES, defect, total_size, tree_size
from ..base.fmt import fmt_num
from ..model import expr as expr_mod
from ..model.spec import load_spec
from ..model.system import Invariant, System, build_system, inverse, with_annihilator
from ..sweeps.writers import atomic_output, line_ending, read_text_as_is

T = TypeVar("T")

SCHEMA = "idapbc.invariants/1"

#: Relative residual below which a sampled expression counts as identically zero
#: (the same threshold as the ``pde`` model check).
ZERO_TOL = 1e-20
#: Seeded points near q_d used by the numeric tests of this module.
POINTS = 12


# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------


class InvMethod(StrEnum):
    """The method that produced the invariants (or ``none``)."""

    CONSTANT = "constant"
    ONE_COORDINATE = "one-coordinate"
    CHARACTERISTICS = "characteristics"
    NONE = "none"

    @property
    def heading(self) -> str:
        """The method's number and name as the report prints it."""
        return {
            "constant": "method 1, Gamma constant up to a factor: linear invariants from null(Gamma(q_d))",
            "one-coordinate": "method 2, reduction by one coordinate: z_i = q_i - integral",
            "characteristics": "method 3, first integrals of the characteristic system (dsolve)",
            "none": "method 4, Frobenius integrability; no closed form",
        }[self.value]


class InvStatus(StrEnum):
    """Outcome of a derivation (the command's exit code is :func:`idapbc_cli.cli.exit_code`'s)."""

    FOUND = "found"  # m verified, independent invariants
    UNVERIFIED = "unverified"  # found, but a check is undecided (free parameters)
    DEPENDENT = "dependent"  # verified, but the gradients at q_d have rank < m
    NOT_FOUND = "not-found"  # no closed form found (method 4)
    NOT_INTEGRABLE = "not-integrable"  # Frobenius fails: fewer than m invariants exist


class FunctionClass(StrEnum):
    """A coarse class of a function of q, to compare derived and given invariants."""

    LINEAR = "linear"
    POLYNOMIAL = "polynomial"
    RATIONAL = "rational"
    TRANSCENDENTAL = "transcendental"


@dataclass(frozen=True)
class Attempt:
    """One method tried: whether it produced the invariants, and why (not)."""

    method: InvMethod
    succeeded: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form ``{method, succeeded, detail}``."""
        return {"method": self.method.value, "succeeded": self.succeeded, "detail": self.detail}


@dataclass(frozen=True)
class DerivedInvariant:
    """One derived invariant with the model checks it went through."""

    expr: sp.Expr
    text: str
    gain: str
    function_class: FunctionClass
    grad_at_qd: tuple[sp.Expr, ...]
    checks: tuple[Check, ...]

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "expr": self.text,
            "gain": self.gain,
            "class": self.function_class.value,
            "grad_at_qd": [_num_or_text(g) for g in self.grad_at_qd],
            "checks": [c.as_dict() for c in self.checks],
        }


@dataclass(frozen=True)
class Frobenius:
    """Integrability of the distribution spanned by the rows of Gamma (method 4)."""

    involutive: bool | None
    rank: int | None  # rank of the rows of Gamma and their Lie brackets near q_d
    detail: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form ``{involutive, rank, detail}``."""
        return {"involutive": self.involutive, "rank": self.rank, "detail": self.detail}


@dataclass(frozen=True)
class Comparison:
    """The derived invariants against the file's own (when it has them)."""

    rank: int | None  # the rank of d(z_given, z_derived)/dq, the same at every point used
    points: int
    same_functions: bool | None
    given_classes: tuple[FunctionClass, ...]

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "rank": self.rank,
            "points": self.points,
            "same_functions": self.same_functions,
            "given_classes": [c.value for c in self.given_classes],
        }


@dataclass(frozen=True)
class InvariantsResult:
    """Everything ``idapbc invariants`` found for one file."""

    path: str
    system: str
    n: int
    m: int
    gamma: tuple[tuple[str, ...], ...]
    method: InvMethod
    status: InvStatus
    attempts: tuple[Attempt, ...]
    invariants: tuple[DerivedInvariant, ...]
    rank_at_qd: int | None
    dependencies: tuple[str, ...]
    characteristic: tuple[str, ...]
    frobenius: Frobenius | None
    comparison: Comparison | None
    reason: str
    written: str | None = None
    write_error: str | None = None


# ---------------------------------------------------------------------------
# Size bounds of the symbolic steps
# ---------------------------------------------------------------------------

#: Nodes of the input of one symbolic step (a null space, a determinant, an integral, a
#: dsolve, a solve for the constant, a rank): beyond it the step is not run ("too large").
MAX_STEP_NODES = 1500
#: Nodes of an antiderivative or first integral accepted as a closed form; a larger one
#: (sympy returns some of thousands of nodes) is refused before it is differentiated.
MAX_RESULT_NODES = 1500
#: What makes a result of ``integrate`` or ``dsolve`` no closed form: sums over roots of a
#: polynomial (``RootSum``, ``RootOf``), unevaluated integrals, ``exp_polar`` branches and
#: special functions sympy cannot differentiate back into the integrand cheaply.
_NOT_CLOSED = (sp.RootSum, sp.CRootOf, sp.Integral, sp.exp_polar, sp.Piecewise, sp.meijerg, sp.hyper)


#: The classes of first-order ODE whose ``dsolve`` gives a closed form directly (in the
#: order sympy prefers them); an ODE of no such class (only ``1st_power_series`` or
#: ``lie_group`` apply) is "no closed form", decided before anything slow runs.
_CLOSED_FORM_HINTS = frozenset({
    "factorable", "nth_algebraic", "separable", "1st_exact", "1st_linear", "Bernoulli",
    "1st_rational_riccati", "Riccati_special_minus2", "1st_homogeneous_coeff_best",
    "1st_homogeneous_coeff_subs_indep_div_dep", "1st_homogeneous_coeff_subs_dep_div_indep",
    "almost_linear", "linear_coefficients", "separable_reduced",
})


#: What sympy raises on results it produced itself (an antiderivative with ``exp_polar``
#: it cannot evaluate, "Invalid limits", a recursion too deep): no closed form.
_SYMPY_FAILURES = (
    ArithmeticError, AttributeError, LookupError, NameError, NotImplementedError, RecursionError, TypeError, ValueError,
)


@dataclass(frozen=True)
class Bounded:
    """What :func:`bounded` returned: the value, or why there is none."""

    value: Any
    ok: bool
    why: str


def bounded(fn: Callable[[], T], inputs: Sequence[object], limit: int = MAX_STEP_NODES) -> Bounded:
    """Run the symbolic step ``fn()`` when its ``inputs`` are small enough.

    The size of ``inputs`` (nodes of the expressions and matrix entries,
    :func:`idapbc_cli.base.exact.total_size`) is measured before the call: beyond
    ``limit`` the step is not run, so the outcome is the same on every machine
    and in every thread.  Any exception of ``fn`` is an answer too ("sympy
    could not": ``NotImplementedError``, ``ValueError("Invalid limits")``, a
    ``NameError`` on ``exp_polar``, a ``RecursionError``), reported in ``why``.
    A step that hangs is ended by the deadline of the whole job
    (:mod:`idapbc_cli.base.deadline`), as inconclusive.

    Parameters
    ----------
    fn
        The step, without arguments.
    inputs
        The expressions or matrices it works on.
    limit
        The most nodes they may have in all.

    Returns
    -------
    Bounded
        ``ok`` with ``value`` when ``fn`` ran and returned, else ``why`` not.
    """
    size = total_size(inputs, limit)
    if size > limit:
        return Bounded(None, False, f"not tried: the input has more than {limit} nodes")
    try:
        value = fn()
    except RecursionError:
        return Bounded(None, False, "sympy gave up (recursion too deep)")
    except Exception as exc:  # noqa: BLE001 - any sympy failure means "not found"
        text = str(exc).splitlines()[0][:80] if str(exc) else ""
        return Bounded(None, False, f"sympy gave up ({type(exc).__name__}{': ' + text if text else ''})")
    return Bounded(value, True, "")


def closed_form_defect(e: object) -> str | None:
    """Why ``e`` (an antiderivative, a first integral) is not a usable closed form, or None."""
    if not isinstance(e, sp.Basic):
        return None
    if tree_size(e, MAX_RESULT_NODES) > MAX_RESULT_NODES:
        return f"more than {MAX_RESULT_NODES} nodes"
    bad = sorted({type(x).__name__ for x in sp.preorder_traversal(e) if isinstance(x, _NOT_CLOSED)})
    if bad:
        return "it contains " + ", ".join(bad)
    return None


# ---------------------------------------------------------------------------
# Small symbolic helpers
# ---------------------------------------------------------------------------


class _FilePrinter(StrPrinter):
    """sympy's string printer, in the file's expression language (``abs``, not ``Abs``)."""

    def _print_Abs(self, expr: sp.Abs) -> str:
        return f"abs({self._print(expr.args[0])})"


def expression_text(e: sp.Expr) -> str:
    """``e`` as expression text of a system file."""
    return str(_FilePrinter({"order": None}).doprint(e))


def _num_or_text(e: sp.Expr) -> float | str:
    if e.free_symbols:
        return sp.sstr(e)
    return float(sp.N(e, 30))


def function_class(e: sp.Expr, q: Sequence[sp.Symbol]) -> FunctionClass:
    """Linear, polynomial, rational or transcendental in the coordinates ``q``.

    Parameters
    ----------
    e
        A function of the coordinates (parameters may remain as symbols).
    q
        The coordinates.

    Returns
    -------
    FunctionClass
        The class; transcendental when it cannot be decided (too large to expand).
    """
    res = bounded(lambda: _function_class(e, q), [e])
    return res.value if res.ok else FunctionClass.TRANSCENDENTAL  # type: ignore[no-any-return]


def _function_class(e: sp.Expr, q: Sequence[sp.Symbol]) -> FunctionClass:
    e = sp.expand(e)
    try:
        poly = sp.Poly(e, *q)
    except sp.PolynomialError:
        poly = None
    if poly is not None and all(not (c.free_symbols & set(q)) for c in poly.coeffs()):
        return FunctionClass.LINEAR if poly.total_degree() <= 1 else FunctionClass.POLYNOMIAL
    num, den = sp.fraction(sp.together(e))
    for part in (num, den):
        try:
            sp.Poly(part, *q)
        except sp.PolynomialError:
            return FunctionClass.TRANSCENDENTAL
    return FunctionClass.RATIONAL


def _grounded_qd(s: System) -> dict[sp.Symbol, sp.Expr]:
    return {x: v.xreplace(s.param_values) for x, v in zip(s.q, s.qd, strict=True)}


def _free(s: System, exprs: Sequence[sp.Expr]) -> bool:
    """True when parameters (not coordinates) remain in ``exprs`` or in q_d."""
    qs = set(s.q)
    if any(e.free_symbols - qs for e in exprs):
        return True
    return any(v.free_symbols for v in _grounded_qd(s).values())


def _norm(exprs: Sequence[sp.Expr]) -> sp.Expr:
    return sp.sqrt(sum((e**2 for e in exprs), sp.S.Zero))


def vanishes(s: System, exprs: Sequence[sp.Expr], scale: Sequence[sp.Expr]) -> bool | None:
    """Whether ``exprs`` vanish identically near q_d (relative to ``|scale|``).

    Without free parameters: 30-digit values at seeded points within 0.3 of
    q_d, like the ``pde`` check (the checks confirm every result anyway).  With
    free parameters: ``simplify`` (on at most
    :data:`idapbc_cli.base.exact.MAX_SIMPLIFY_NODES` nodes); None when undecided.

    Parameters
    ----------
    s
        The system (for q_d and the parameter values).
    exprs
        Expressions in the coordinates, parameters substituted.
    scale
        Entries whose norm sets the scale of the residual.

    Returns
    -------
    bool or None
        True when they vanish, False when they do not, None when undecided.
    """
    exprs = [sp.expand(e) for e in exprs]
    if all(e == 0 for e in exprs):
        return True
    if _free(s, [*exprs, *scale]):
        for e in exprs:
            res = bounded(_simplifies_to_zero(e), [e], MAX_SIMPLIFY_NODES)
            if not res.ok or not res.value:
                return None  # simplify not finding 0 does not show the expression is not 0
        return True
    got = sampled_residual(s, exprs, _norm(scale) or sp.S.One, points=POINTS, seed=20261215)
    if got.used == 0:
        return None
    return got.worst <= ZERO_TOL


def _quick(fn: Callable[[sp.Expr], sp.Expr], e: sp.Expr) -> sp.Expr:
    """``fn(e)`` (a cancel, an expansion) on at most :data:`MAX_CANCEL_NODES` nodes, else ``e`` unchanged."""
    res = bounded(lambda: fn(e), [e], MAX_CANCEL_NODES)
    return res.value if res.ok else e  # type: ignore[no-any-return]


def _det(A: sp.Matrix) -> Callable[[], sp.Expr]:
    return lambda: A.det()


def _pivot_solve(GP: sp.Matrix, GF: sp.Matrix) -> Callable[[], sp.Matrix]:
    """``-GP^-1 GF`` (adjugate over determinant: no simplification of symbolic entries)."""
    return lambda: -((GP.inv() if GP.shape == (1, 1) else inverse(GP)) * GF)


def _simplifies_to_zero(e: sp.Expr) -> Callable[[], bool]:
    return lambda: bool(sp.simplify(e) == 0)


def _solver(e: sp.Expr, C: sp.Symbol) -> Callable[[], list[sp.Expr]]:
    return lambda: list(sp.solve(e, C))


def _real_branch(e: sp.Expr, at: dict[sp.Symbol, sp.Expr]) -> sp.Expr:
    """Replace complex branches by real ones that differ by a constant.

    ``log(u)`` with ``u(q_d) < 0`` becomes ``log(-u)`` (sympy integrates
    ``1/cos`` to ``log(sin - 1)``), and ``atanh(u)`` with ``|u(q_d)| > 1``
    becomes ``atanh(1/u)``; both change the function by a constant only, which
    does not change its gradient.
    """
    reps: dict[sp.Expr, sp.Expr] = {}
    for f in e.atoms(sp.log, sp.atanh):
        try:
            v = complex(sp.N(f.args[0].xreplace(at), 30))
        except (TypeError, ValueError):
            continue
        if abs(v.imag) > 1e-25 * max(1.0, abs(v.real)):
            continue
        if isinstance(f, sp.log) and v.real < 0:
            reps[f] = sp.log(sp.expand(-f.args[0]))
        elif isinstance(f, sp.atanh) and abs(v.real) > 1:
            reps[f] = sp.atanh(1 / f.args[0])
    return e.xreplace(reps) if reps else e


def _real_at_qd(e: sp.Expr, at: dict[sp.Symbol, sp.Expr]) -> bool:
    v = e.xreplace(at)
    return defect(v) is None


# ---------------------------------------------------------------------------
# Gamma
# ---------------------------------------------------------------------------


def gamma_matrix(s: System) -> sp.Matrix:
    """``G_perp M_d M^-1`` up to a nonzero scalar factor, parameters substituted.

    ``G_perp adj(M_d^-1) adj(M)`` (or ``G_perp M_d adj(M)`` when M_d is given)
    has no denominators and differs from Gamma by the factor
    ``1 / (det M det M_d^-1)``, which leaves (6) unchanged.
    """
    s = with_annihilator(s)
    assert s.G_perp is not None
    Md_part = s.Md if s.Md is not None else s.Md_inv.adjugate()  # type: ignore[union-attr]
    left = s.G_perp * Md_part * s.M.adjugate()
    return left.xreplace(s.param_values).applyfunc(lambda e: _quick(sp.expand, e))


def characteristic_system(s: System, gamma: sp.Matrix) -> tuple[str, ...]:
    """The characteristic system of (6) as text lines, one vector field per row of Gamma."""
    lines = []
    rows = gamma.shape[0]
    for r in range(rows):
        var = "s" if rows == 1 else f"s{r + 1}"
        for x, g in zip(s.q, gamma.row(r), strict=True):
            lines.append(f"d{x}/d{var} = {sp.sstr(_quick(sp.factor_terms, g))}")
    if rows == 1 and s.n == 2 and gamma[0, 1] != 0:
        ratio = _quick(lambda e: sp.factor_terms(sp.cancel(e)), gamma[0, 0] / gamma[0, 1])
        lines.append(f"i.e. d{s.q[0]}/d{s.q[1]} = {sp.sstr(ratio)}")
    return tuple(lines)


# ---------------------------------------------------------------------------
# The methods; each returns candidate invariants or the reason it does not apply
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Candidates:
    exprs: tuple[sp.Expr, ...] | None
    detail: str


def _method_constant(s: System, gamma: sp.Matrix) -> _Candidates:
    at = _grounded_qd(s)
    G0 = gamma.xreplace(at)
    res = bounded(lambda: G0.nullspace(simplify=True), [G0])
    if not res.ok:
        return _Candidates(None, f"null space of Gamma(q_d): {res.why}")
    basis: list[sp.Matrix] = res.value
    if len(basis) != s.m:
        return _Candidates(None, f"Gamma(q_d) has rank {s.n - len(basis)}, expected {s.n - s.m}")
    for v in basis:
        residual = list(gamma * v)
        zero = vanishes(s, residual, [*gamma, *v])
        if not zero:
            shown = ", ".join(sp.sstr(sp.nsimplify(x)) for x in v)
            how = "is not zero" if zero is False else "was not shown to vanish"
            what = "Gamma(q) is not phi(q) Gamma(q_d)" if gamma.shape[0] == 1 else "the null space of Gamma(q) is not constant"
            return _Candidates(None, f"Gamma(q) v {how} for v = ({shown}) in null(Gamma(q_d)): {what}")
    zs = tuple(sp.expand(sum((c * x for c, x in zip(v, s.q, strict=True)), sp.S.Zero)) for v in basis)
    return _Candidates(zs, f"Gamma(q) v = 0 identically for the {len(basis)} vector(s) v spanning null(Gamma(q_d))")


def _depends_only_on(s: System, e: sp.Expr, keep: set[sp.Symbol]) -> bool | None:
    """Whether ``e`` depends on the coordinates in ``keep`` only (near q_d)."""
    others = [x for x in s.q if x not in keep and e.has(x)]
    if not others:
        return True
    derivs = [sp.diff(e, x) for x in others]
    return vanishes(s, derivs, [e, sp.S.One])


def _integrate(c: sp.Expr, x: sp.Symbol, at: dict[sp.Symbol, sp.Expr]) -> tuple[sp.Expr | None, str]:
    """An antiderivative of ``c(x)`` that is real at q_d, or why there is none."""
    if not c.has(x):
        return c * x, ""
    res = bounded(lambda: sp.integrate(c, x), [c])
    if not res.ok:
        return None, f"integral of {sp.sstr(c)} d{x}: {res.why}"
    F = res.value
    if F.has(sp.Integral):
        return None, f"sympy found no closed form for the integral of {sp.sstr(c)} d{x}"
    why = closed_form_defect(F)
    if why is not None:
        return None, f"no closed form for the integral of {sp.sstr(c)} d{x}: {why}"
    F = _real_branch(F, at)
    if not _real_at_qd(F, at):
        return None, f"the integral of {sp.sstr(c)} d{x} is not real at q_d: {sp.sstr(F)}"
    return F, ""


def _method_one_coordinate(s: System, gamma: sp.Matrix) -> _Candidates:
    n, k = s.n, gamma.shape[0]
    at = _grounded_qd(s)
    reasons: list[str] = []
    for P in combinations(range(n), k):
        F = [i for i in range(n) if i not in P]
        GP = gamma.extract(list(range(k)), list(P))
        label = ", ".join(str(s.q[p]) for p in P)
        GP0 = GP.xreplace(at)
        det0 = bounded(_det(GP0), [GP0])
        if not det0.ok:
            reasons.append(f"pivots {label}: det Gamma_P(q_d): {det0.why}")
            continue
        if det0.value == 0 or (not det0.value.free_symbols and sp.N(det0.value, 30) == 0):
            continue
        GF = gamma.extract(list(range(k)), F)
        solved = bounded(_pivot_solve(GP, GF), [GP, GF])
        if not solved.ok:
            reasons.append(f"pivots {label}: -Gamma_P^-1 Gamma_F: {solved.why}")
            continue
        C = solved.value
        ok = True
        cs: dict[tuple[int, int], sp.Expr] = {}
        for a, p in enumerate(P):
            for b, f in enumerate(F):
                c = _quick(sp.cancel, C[a, b])
                only = _depends_only_on(s, c, {s.q[p]})
                if not only:
                    ok = False
                    reasons.append(
                        f"with q_j = {label}: the ratio for {s.q[f]} depends on more than {s.q[p]}"
                        if k == 1
                        else f"pivots {label}: c[{s.q[p]},{s.q[f]}] depends on more than {s.q[p]}"
                    )
                    break
                fix = {x: at[x] for x in s.q if x != s.q[p]}
                cs[(a, b)] = _quick(sp.cancel, c.xreplace(fix))
            if not ok:
                break
        if not ok:
            continue
        zs = []
        for b, f in enumerate(F):
            z = s.q[f]
            for a, p in enumerate(P):
                Fi, why = _integrate(cs[(a, b)], s.q[p], at)
                if Fi is None:
                    ok = False
                    reasons.append(why)
                    break
                z = z + Fi
            if not ok:
                break
            zs.append(sp.expand(z))
        if ok:
            what = f"Gamma_i/Gamma_j depends on q_j = {label} alone" if k == 1 else f"null(Gamma) is spanned by e_f + sum_p c_pf e_p, each c_pf depending on its pivot q_p alone (pivots {label})"
            return _Candidates(tuple(zs), what)
    return _Candidates(None, "; ".join(dict.fromkeys(reasons)) or "no pivot coordinate with Gamma_j(q_d) != 0")


def _first_integral(
    s: System, i: int, j: int, ratio: sp.Expr, at: dict[sp.Symbol, sp.Expr]
) -> tuple[sp.Expr | None, str]:
    """A first integral of ``dq_i/dq_j = ratio(q_i, q_j)`` via dsolve, or why there is none."""
    qi, qj = s.q[i], s.q[j]
    f = sp.Function("f")
    rhs = ratio.xreplace({qi: f(qj)})
    ode = sp.Eq(f(qj).diff(qj), rhs)
    kinds = bounded(lambda: sp.classify_ode(ode, f(qj)), [rhs])
    if not kinds.ok:
        return None, f"dsolve of d{qi}/d{qj} = {sp.sstr(ratio)}: {kinds.why}"
    hints = [h for h in kinds.value if h in _CLOSED_FORM_HINTS]
    if not hints:
        # Only series or Lie-group methods apply: they give no closed form, and can run for minutes.
        return None, f"dsolve of d{qi}/d{qj} = {sp.sstr(ratio)}: no closed-form method applies ({', '.join(kinds.value) or 'none'})"
    res = bounded(lambda: sp.dsolve(ode, f(qj), hint=hints[0]), [rhs])
    if not res.ok:
        return None, f"dsolve of d{qi}/d{qj} = {sp.sstr(ratio)}: {res.why}"
    sols = res.value if isinstance(res.value, list) else [res.value]
    whys: list[str] = []
    for sol in sols:
        e = (sol.lhs - sol.rhs).subs(f(qj), qi)
        why = closed_form_defect(e)
        if why is not None:
            whys.append(f"no closed form: {why}")
            continue
        consts = sorted((c for c in e.free_symbols if c.name.startswith("C") and c not in s.q and c not in s.params), key=str)
        if len(consts) != 1 or e.has(f):
            whys.append("the solution has no single integration constant")
            continue
        C = consts[0]
        got = bounded(_solver(e, C), [e])
        if not got.ok or not got.value:
            whys.append(f"solving for the constant: {got.why or 'no solution'}")
            continue
        for cand in got.value:
            if closed_form_defect(cand) is not None:
                continue
            cand = _real_branch(sp.expand(cand), at)
            if cand.has(sp.I) or not _real_at_qd(cand, at):
                continue
            return cand, ""
        whys.append("no real first integral at q_d")
    return None, f"dsolve of d{qi}/d{qj} = {sp.sstr(ratio)}: " + "; ".join(dict.fromkeys(whys))


def _method_characteristics(s: System, gamma: sp.Matrix) -> _Candidates:
    if gamma.shape[0] != 1:
        return _Candidates(None, "applies only when n - m = 1")
    n = s.n
    at = _grounded_qd(s)
    row = list(gamma.row(0))
    found: list[sp.Expr] = []
    reasons: list[str] = []
    zero_coords: set[sp.Symbol] = set()
    for i, g in enumerate(row):
        if vanishes(s, [g], row):
            zero_coords.add(s.q[i])
            found.append(s.q[i])
    live = [i for i in range(n) if s.q[i] not in zero_coords]
    for i, j in ((i, j) for j in live for i in live if i != j):
        if len(found) >= s.m:
            break
        if row[j].xreplace(at) == 0:
            continue
        ratio = _quick(sp.cancel, row[i] / row[j])
        keep = {s.q[i], s.q[j], *zero_coords}
        only = _depends_only_on(s, ratio, keep)
        if not only:
            reasons.append(f"d{s.q[i]}/d{s.q[j]} = Gamma_{i + 1}/Gamma_{j + 1} depends on more than {s.q[i]}, {s.q[j]}")
            continue
        fix = {x: at[x] for x in s.q if x not in keep}
        F, why = _first_integral(s, i, j, _quick(sp.cancel, ratio.xreplace(fix)), at)
        if F is None:
            reasons.append(why)
            continue
        if _rank_at_qd([*found, F], s) == len(found) + 1:
            found.append(F)
    if len(found) >= s.m:
        return _Candidates(tuple(found[: s.m]), f"{s.m} first integral(s) of dq/ds = Gamma(q)^T")
    got = f"found {len(found)} of {s.m} first integrals" + (f" ({', '.join(sp.sstr(z) for z in found)})" if found else "")
    return _Candidates(None, "; ".join([got, *dict.fromkeys(reasons)]))


def frobenius(s: System, gamma: sp.Matrix) -> Frobenius:
    """Involutivity of the distribution spanned by the rows of Gamma near q_d.

    m functionally independent solutions of (6) exist near q_d iff the
    distribution is involutive (Frobenius); one vector field always is.  The
    rows and their Lie brackets are evaluated at q_d and at seeded points
    near it (30 digits); a rank above n - m anywhere there means fewer than m
    invariants exist.

    Parameters
    ----------
    s
        The system.
    gamma
        ``Gamma(q)`` from :func:`gamma_matrix`.

    Returns
    -------
    Frobenius
        ``involutive`` True, False, or None when undecided.
    """
    k, n = gamma.shape
    r0 = _numeric_rank(gamma.xreplace(_grounded_qd(s))) if not _free(s, list(gamma)) else k
    if r0 is not None and r0 < k:
        return Frobenius(None, r0, f"Gamma(q_d) has rank {r0} < n - m = {k}: (6) is singular at q_d (run `idapbc validate`)")
    if k == 1:
        return Frobenius(True, 1, "one vector field (n - m = 1) is always integrable: n - 1 = m independent invariants exist near q_d")
    fields = [sp.Matrix(gamma.row(r)).T for r in range(k)]
    q = sp.Matrix(s.q)
    brackets = []
    for a, b in combinations(range(k), 2):
        Xa, Xb = fields[a], fields[b]
        brackets.append(Xb.jacobian(q) * Xa - Xa.jacobian(q) * Xb)
    aug = sp.Matrix.hstack(*fields, *brackets)
    if _free(s, list(aug)):
        aug0 = aug.xreplace(_grounded_qd(s))
        res = bounded(lambda: aug0.rank(simplify=True), [aug0])
        if not res.ok:
            return Frobenius(None, None, f"the Lie brackets depend on free parameters: {res.why}")
        r = int(res.value)
        return Frobenius(r == k, r, f"rank of the rows of Gamma and their Lie brackets at q_d: {r}")
    import numpy as np

    fn = expr_mod.numeric_function(list(s.q), aug, modules="mpmath")
    from ..analysis.model_checks import points_near_qd

    ranks = []
    for t, pt in enumerate(points_near_qd(s, 7)):
        if t >= POINTS:
            break
        try:
            A = np.array(fn(*pt).tolist(), dtype=complex).real
        except (ZeroDivisionError, ValueError, TypeError, OverflowError):
            continue
        if not np.all(np.isfinite(A)):
            continue
        sv = np.linalg.svd(A, compute_uv=False)
        ranks.append(int(np.sum(sv > 1e-9 * max(1.0, float(sv[0]) if len(sv) else 1.0))))
    if not ranks:
        return Frobenius(None, None, "the Lie brackets could not be evaluated near q_d")
    r = max(ranks)
    if r == k:
        return Frobenius(True, r, f"the Lie brackets of the rows of Gamma stay in their span (rank {k}) near q_d: involutive, so m = {n - k} independent invariants exist")
    return Frobenius(False, r, f"the Lie brackets of the rows of Gamma leave their span (rank {r} > {k}) near q_d: not involutive, so at most {n - r} < m = {n - k} independent invariants exist; change M_d")


# ---------------------------------------------------------------------------
# Verification
# ---------------------------------------------------------------------------


def _gradients_at_qd(zs: Sequence[sp.Expr], s: System) -> sp.Matrix:
    at = _grounded_qd(s)
    return sp.Matrix([[sp.diff(z, x).xreplace(at) for x in s.q] for z in zs])


def _rank_at_qd(zs: Sequence[sp.Expr], s: System) -> int | None:
    """Rank of the gradients at q_d (numeric at 30 digits; sympy with free parameters)."""
    Gm = _gradients_at_qd(zs, s)
    if any(e.free_symbols for e in Gm):
        res = bounded(lambda: Gm.rank(simplify=True), [Gm])
        return int(res.value) if res.ok else None
    return _numeric_rank(Gm)


def _numeric_rank(Gm: sp.Matrix) -> int | None:
    import numpy as np

    try:
        A = np.array(Gm.evalf(30).tolist(), dtype=complex)
    except (TypeError, ValueError):
        return None
    if not np.all(np.isfinite(A)) or A.size == 0:
        return None
    sv = np.linalg.svd(A.real, compute_uv=False)
    return int(np.sum(sv > 1e-12 * max(1.0, float(sv[0]))))


def _dependencies(grads: sp.Matrix, labels: Sequence[str]) -> tuple[str, ...]:
    """Relations ``sum_i c_i grad z_i = 0`` at q_d, as text."""
    numeric = not any(e.free_symbols for e in grads)
    M = grads.T
    if numeric:
        M = M.applyfunc(lambda e: e if e.is_Rational else sp.Float(sp.N(e, 30), 30))
        basis = M.nullspace(iszerofunc=lambda x: abs(sp.N(x)) < 1e-20)
    else:
        basis = M.nullspace(simplify=True)
    out = []
    for v in basis:
        terms = []
        for c, lab in zip(v, labels, strict=True):
            if (c.is_number and abs(sp.N(c)) < 1e-20) or c == 0:
                continue
            shown = fmt_num(c, 4) if c.is_number else sp.sstr(c)
            terms.append(f"{shown}*grad {lab}")
        out.append(" + ".join(terms).replace("+ -", "- ") + " = 0 at q_d")
    return tuple(out)


def _check_invariants(s: System, zs: Sequence[sp.Expr], gains: Sequence[str]) -> list[tuple[Check, ...]]:
    """The ``pde`` and ``invariant_gradient`` checks of each candidate, in order."""
    pos = s.spec.key_pos.get("invariants", Position(s.spec.path, 1, 1))
    invs = tuple(Invariant(z, g, expression_text(z), pos) for z, g in zip(zs, gains, strict=True))
    trial = dataclasses.replace(s, invariants=invs)
    checks = [c for c in run_checks(trial) if c.id in ("pde", "invariant_gradient")]
    pde = [c for c in checks if c.id == "pde"]
    grad = [c for c in checks if c.id == "invariant_gradient"]
    if len(pde) != len(zs) or len(grad) != len(zs):
        # run_checks stopped early (a dimension error): nothing verified.
        return [(Check("pde", CheckStatus.SKIP, "not run: the model's dimensions do not match"),) for _ in zs]
    return [(a, b) for a, b in zip(pde, grad, strict=True)]


def _roundtrip_ok(s: System, z: sp.Expr, text: str) -> str | None:
    """None when ``text`` parses back (safely) to ``z``; else why it cannot be written."""
    names: dict[str, sp.Expr] = {str(x): x for x in s.q}
    names.update({str(p): p for p in s.free})
    try:
        back = expr_mod.parse_expression(text, names, exact_decimals=True)
    except ExpressionError as exc:
        return f"cannot be written in the expression language of a system file ({exc.message})"
    if sp.expand(back - z) != 0:
        res = vanishes(s, [back - z], [z, sp.S.One])
        if not res:
            return "its text does not parse back to the same function"
    return None


def gain_names_for(s: System, m: int, given: Sequence[str] = ()) -> tuple[str, ...]:
    """One gain name per invariant: the file's own when it has m of them, else k or k1..km.

    The file's own names are those of its invariants, else those of its
    ``gains`` key (``given``), so that the written file's ``gains`` still match.
    """
    own = list(dict.fromkeys(inv.gain for inv in s.invariants))
    if len(own) == m and len(s.invariants) == m:
        return tuple(own)
    if len(given) == m:
        return tuple(given)
    taken = {str(x) for x in s.q} | {str(p) for p in s.params} | {f"p{i + 1}" for i in range(s.n)}
    base = ["k"] if m == 1 else [f"k{i + 1}" for i in range(m)]
    out = []
    for b in base:
        name = b
        while name in taken:
            name = name + "_"
        out.append(name)
    return tuple(out)


def compare_with_given(s: System, zs: Sequence[sp.Expr], points: int = 50) -> Comparison | None:
    """Rank of d(z_given, z_derived)/dq at seeded points near q_d: m means the same functions.

    Parameters
    ----------
    s
        The system; its own invariants are the given ones.
    zs
        The derived invariants.
    points
        How many points (within 0.3 of q_d, 30 digits) must be evaluable.

    Returns
    -------
    Comparison or None
        None when the file has no invariants; ``same_functions`` None when
        free parameters remain or no point could be evaluated.
    """
    if not s.invariants:
        return None
    given = [inv.expr.xreplace(s.param_values) for inv in s.invariants]
    classes = tuple(function_class(z, s.q) for z in given)
    rows = [[sp.diff(z, x) for x in s.q] for z in [*given, *zs]]
    if _free(s, [e for r in rows for e in r]):
        return Comparison(None, 0, None, classes)
    import mpmath
    import numpy as np

    from ..analysis.model_checks import points_near_qd

    fn = expr_mod.numeric_function(list(s.q), rows, modules="mpmath")
    ranks: set[int] = set()
    used = 0
    for t, pt in enumerate(points_near_qd(s, 50)):
        if used >= points or t >= 10 * points:
            break
        with mpmath.workdps(30):
            try:
                A = np.array([[complex(v) for v in r] for r in fn(*[mpmath.mpf(x) for x in pt])])
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                continue
        if not np.all(np.isfinite(A)) or np.abs(A.imag).max() > 1e-12 * max(1.0, np.abs(A.real).max()):
            continue
        sv = np.linalg.svd(A.real, compute_uv=False)
        ranks.add(int(np.sum(sv > 1e-9 * max(1.0, float(sv[0])))))
        used += 1
    if not ranks:
        return Comparison(None, 0, None, classes)
    r = max(ranks)
    return Comparison(r, used, r == s.m and len(ranks) == 1, classes)


# ---------------------------------------------------------------------------
# The derivation
# ---------------------------------------------------------------------------


def _check_dimensions(s: System) -> None:
    """Raise a located error when M, M_d, G or G_perp do not fit n coordinates."""
    n, m = s.n, s.m
    top = Position(s.spec.path, 1, 1)
    problems: list[Problem] = []

    def bad(key: str, message: str) -> None:
        problems.append(Problem(message, s.spec.key_pos.get(key, top)))

    Md_key, Md_any = ("Md", s.Md) if s.Md is not None else ("Md_inv", s.Md_inv)
    if s.M.shape != (n, n):
        bad("M", f"M is {s.M.shape[0]}x{s.M.shape[1]}, expected {n}x{n}")
    if Md_any is not None and Md_any.shape != (n, n):
        bad(Md_key, f"{Md_key} is {Md_any.shape[0]}x{Md_any.shape[1]}, expected {n}x{n}")
    if s.G.shape[0] != n:
        bad("G", f"G has {s.G.shape[0]} rows, expected {n} (one per coordinate)")
    elif not 1 <= m < n:
        bad("G", f"G has {m} columns, expected 1 to {n - 1}: with m = n there is nothing to solve")
    elif s.G_perp is not None and s.G_perp.shape != (n - m, n):
        bad("G_perp", f"G_perp is {s.G_perp.shape[0]}x{s.G_perp.shape[1]}, expected {n - m}x{n}")
    if problems:
        raise SpecError(problems)


def derive_invariants(system: System, *, gain_names: Sequence[str] = ()) -> InvariantsResult:
    """Derive m functionally independent invariants of (6) for a built system.

    Parameters
    ----------
    system
        The system (its own ``invariants``, if any, are only compared with).
    gain_names
        The names of the file's ``gains`` key, used for the invariants when
        there are m of them (see :func:`gain_names_for`).

    Returns
    -------
    InvariantsResult
        The method that succeeded, every attempt, the verified invariants and
        the rank of their gradients at q_d; with method 4 the Frobenius report
        and the characteristic system.
    """
    _check_dimensions(system)
    s = with_annihilator(system)
    n, m = s.n, s.m
    base = dict(path=s.spec.path, system=s.name, n=n, m=m)
    gamma = gamma_matrix(s)
    gamma_text = tuple(
        tuple(sp.sstr(_quick(sp.factor_terms, e)) for e in gamma.row(r)) for r in range(gamma.shape[0])
    )
    at = _grounded_qd(s)
    bad = [e for e in gamma.xreplace(at) if defect(e) is not None]
    char = characteristic_system(s, gamma)
    if bad:
        return InvariantsResult(
            **base, gamma=gamma_text, method=InvMethod.NONE, status=InvStatus.NOT_FOUND,  # type: ignore[arg-type]
            attempts=(), invariants=(), rank_at_qd=None, dependencies=(), characteristic=char,
            frobenius=None, comparison=None,
            reason="Gamma = G_perp M_d M^-1 is not defined at q_d; run `idapbc validate`",
        )
    gains = gain_names_for(s, m, gain_names)
    attempts: list[Attempt] = []
    methods: list[tuple[InvMethod, Callable[[System, sp.Matrix], _Candidates]]] = [
        (InvMethod.CONSTANT, _method_constant),
        (InvMethod.ONE_COORDINATE, _method_one_coordinate),
    ]
    if n - m == 1:
        methods.append((InvMethod.CHARACTERISTICS, _method_characteristics))
    best: InvariantsResult | None = None
    for method, fn in methods:
        step(f"invariants: {method.value}")
        try:
            cand = fn(s, gamma)
            if cand.exprs is None:
                attempts.append(Attempt(method, False, cand.detail))
                continue
            zs = list(cand.exprs)  # as derived: sympy's simplify took half the time and shortened none
            texts = [expression_text(z) for z in zs]
            checks = _check_invariants(s, zs, gains)
            failed = [c for cs in checks for c in cs if c.status is CheckStatus.FAIL]
            if failed:
                attempts.append(Attempt(method, False, f"{cand.detail}, but a model check failed: {failed[0].detail}"))
                continue
            rank = _rank_at_qd(zs, s)
            grads = _gradients_at_qd(zs, s)
            derived = tuple(
                DerivedInvariant(z, t, g, function_class(z, s.q), tuple(grads.row(i)), cs)
                for i, (z, t, g, cs) in enumerate(zip(zs, texts, gains, checks, strict=True))
            )
        except _SYMPY_FAILURES as exc:
            # sympy fails on what it produced itself ("Invalid limits", exp_polar, deep recursion):
            # no usable closed form, as when it finds none (exit 3), not a bug of idapbc.
            text = str(exc).splitlines()[0][:80] if str(exc) else ""
            attempts.append(Attempt(method, False, f"no closed form: sympy failed ({type(exc).__name__}{': ' + text if text else ''})"))
            continue
        undecided = any(c.status is not CheckStatus.PASS for cs in checks for c in cs)
        if rank != m:
            labels = [f"z{i + 1}" for i in range(m)]
            deps = _dependencies(grads, labels) if rank is not None else ()
            attempts.append(Attempt(method, False, f"{cand.detail}, but their gradients at q_d have rank {rank}, not m = {m}"))
            if best is None:
                best = InvariantsResult(
                    **base, gamma=gamma_text, method=method, status=InvStatus.DEPENDENT,  # type: ignore[arg-type]
                    attempts=(), invariants=derived, rank_at_qd=rank, dependencies=deps,
                    characteristic=char, frobenius=None, comparison=None,
                    reason=f"the invariants found are not functionally independent at q_d (rank {rank} < m = {m})",
                )
            continue
        attempts.append(Attempt(method, True, cand.detail))
        status = InvStatus.UNVERIFIED if undecided else InvStatus.FOUND
        reason = (
            f"{m} invariant(s) by {method.heading.split(',')[0]}; every pde and invariant_gradient check passes"
            if not undecided
            else f"{m} invariant(s) by {method.heading.split(',')[0]}, but a check is undecided with free parameters"
        )
        return InvariantsResult(
            **base, gamma=gamma_text, method=method, status=status,  # type: ignore[arg-type]
            attempts=tuple(attempts), invariants=derived, rank_at_qd=rank, dependencies=(),
            characteristic=char, frobenius=None, comparison=compare_with_given(s, zs), reason=reason,
        )
    if best is not None:
        return dataclasses.replace(best, attempts=tuple(attempts), frobenius=frobenius(s, gamma))
    step("invariants: Frobenius test")
    fro = frobenius(s, gamma)
    if fro.involutive is False:
        status, reason = InvStatus.NOT_INTEGRABLE, "no full set of invariants exists: " + fro.detail
    else:
        status, reason = InvStatus.NOT_FOUND, "the characteristic system below is left to solve"
    return InvariantsResult(
        **base, gamma=gamma_text, method=InvMethod.NONE, status=status,  # type: ignore[arg-type]
        attempts=tuple(attempts), invariants=(), rank_at_qd=None, dependencies=(),
        characteristic=char, frobenius=fro, comparison=None, reason=reason,
    )


def load_for_invariants(
    path: str | Path, overrides: dict[str, str] | None = None
) -> tuple[System, tuple[str, ...]]:
    """Read a system file that may lack ``invariants``.

    Returns the system built without the file's ``gains`` (their names need
    not match any invariant yet) and the names of those gains.

    Raises
    ------
    SpecError
        For invalid input, located by line and column.
    """
    spec = load_spec(path, partial=True, require_invariants=False)
    names = tuple(name for name, _, _ in spec.gains or ())
    return build_system(dataclasses.replace(spec, gains=None), overrides or {}), names


def run_invariants(
    path: str | Path,
    *,
    overrides: dict[str, str] | None = None,
    output: Path | None = None,
) -> InvariantsResult:
    """``idapbc invariants FILE [-o NEW.yaml]``: derive, verify and optionally write.

    Parameters
    ----------
    path
        The system file; it may omit ``invariants`` or keep them for comparison.
    overrides
        ``--set NAME=VALUE`` pairs (``null`` keeps a parameter a symbol).
    output
        Where to write the completed file; only written when the invariants
        are found and verified.

    Returns
    -------
    InvariantsResult
        With ``written`` set when the file was written, ``write_error`` when
        it could not be.

    Raises
    ------
    IdapbcError
        For invalid input (exit code 2).
    """
    valued = {k: v for k, v in (overrides or {}).items() if v.strip() not in ("null", "~", "")}
    if output is not None and valued:
        # The file written would still say the file's values while its invariants hold
        # for the values set here (check then fails its pde check on it).  A parameter
        # set to null stays a symbol: its invariants hold for the file's value too.
        shown = ", ".join(f"{k} = {v}" for k, v in valued.items())
        raise UsageError(
            f"-o with --set: the invariants would be derived for {shown}, but {output} would keep"
            f" the values of {path}; change the parameters in the file and run invariants -o without --set"
            " (--set NAME=null, which keeps NAME a symbol, is fine)"
        )
    system, gain_names = load_for_invariants(path, overrides)
    res = derive_invariants(system, gain_names=gain_names)
    if output is None:
        return res
    if res.status is not InvStatus.FOUND:
        return dataclasses.replace(res, write_error=f"{output} not written: {res.reason}")
    for inv in res.invariants:
        why = _roundtrip_ok(system, inv.expr, inv.text)
        if why is not None:
            return dataclasses.replace(res, write_error=f"{output} not written: {inv.text}: {why}")
    text = read_text_as_is(Path(path), option="invariants")
    new = fill_invariants(text, [(i.text, i.gain) for i in res.invariants], str(path))
    with atomic_output(output) as fh:
        fh.write(new)
    return dataclasses.replace(res, written=str(output))


# ---------------------------------------------------------------------------
# Writing the completed file
# ---------------------------------------------------------------------------


def _last_line(node: Any) -> int:
    """0-based index of the last line holding content of a PyYAML node."""
    import yaml

    if isinstance(node, yaml.SequenceNode) and not node.flow_style and node.value:
        return _last_line(node.value[-1])
    if isinstance(node, yaml.MappingNode) and not node.flow_style and node.value:
        return _last_line(node.value[-1][1])
    end = node.end_mark
    return int(end.line - 1 if end.column == 0 and end.line > node.start_mark.line else end.line)


def _block(entries: Sequence[tuple[str, str]], indent: int) -> list[str]:
    pad = " " * indent
    lines = ["invariants:\n"]
    for text, gain in entries:
        lines.append(f"{pad}- {{expr: {json.dumps(text)}, gain: {gain}}}\n")
    return lines


def fill_invariants(text: str, entries: Sequence[tuple[str, str]], path: str = "<string>") -> str:
    """The system-file ``text`` with its ``invariants`` replaced by ``entries``.

    Only the lines of the ``invariants`` key are replaced (or new lines are
    inserted after ``Md``/``Md_inv``); every other byte of the file, comments,
    key order and formatting included, stays as it was.  The result is read
    back with ruamel.yaml's round-trip loader and compared with the original
    document with the invariants replaced; a mismatch is an error, never a
    silently changed file.  (A full ruamel.yaml dump is not used because it
    reflows compact nested sequences such as ``- - 0``.)

    Parameters
    ----------
    text
        The system file's text.
    entries
        ``(expression text, gain name)`` per invariant.
    path
        The file name used in errors.

    Returns
    -------
    str
        The completed file's text.

    Raises
    ------
    IdapbcError
        When the file's top level is not a block mapping, or the check fails.
    """
    import yaml
    from ruamel.yaml import YAML

    root = yaml.compose(text, Loader=yaml.SafeLoader)
    if not isinstance(root, yaml.MappingNode) or root.flow_style:
        where = Position(path, root.start_mark.line + 1, root.start_mark.column + 1) if root is not None else None
        raise UsageError("cannot fill in invariants: the top level is not a block mapping (key: value lines)", where)
    eol = line_ending(text)  # the file's own: CRLF and CR files stay so
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith(("\n", "\r")):
        lines[-1] += eol
    keys = [(k.value, k, v) for k, v in root.value if isinstance(k, yaml.ScalarNode)]
    found = [(k, v) for name, k, v in keys if name == "invariants"]
    if found:
        k, v = found[0]
        indent = 2
        if isinstance(v, yaml.SequenceNode) and v.value and not v.flow_style:
            indent = v.value[0].start_mark.column - 2
            indent = max(indent, 0)
        start, stop = k.start_mark.line, _last_line(v) + 1
    else:
        anchor = [v for name, _, v in keys if name in ("Md", "Md_inv")]
        after = _last_line(anchor[0]) + 1 if anchor else len(lines)
        start = stop = after
        seqs = [v for _, _, v in keys if isinstance(v, yaml.SequenceNode) and not v.flow_style and v.value]
        indent = max(seqs[0].value[0].start_mark.column - 2, 0) if seqs else 2
    new = "".join(lines[:start] + [ln.replace("\n", eol) for ln in _block(entries, indent)] + lines[stop:])

    rt = YAML(typ="rt")
    try:
        before = rt.load(text)
        after_doc = rt.load(new)
    except Exception as exc:  # noqa: BLE001 - ruamel's errors have no common base worth naming
        raise IdapbcError(f"{path}: the completed file could not be read back with ruamel.yaml: {exc}") from None
    expected = json.loads(json.dumps(before, default=str))
    expected["invariants"] = [{"expr": t, "gain": g} for t, g in entries]
    got = json.loads(json.dumps(after_doc, default=str))
    if got != expected:
        raise IdapbcError(f"{path}: internal error: the completed file does not read back as expected")
    return new


# ---------------------------------------------------------------------------
# Rendering (pure functions of the result)
# ---------------------------------------------------------------------------


def invariants_dict(res: InvariantsResult, *, exit_code: int) -> dict[str, Any]:
    """The JSON document ``idapbc.invariants/1`` of a result; ``exit_code`` is the command's (:func:`idapbc_cli.cli.exit_code`)."""
    return {
        "schema": SCHEMA,
        "file": res.path,
        "system": res.system,
        "n": res.n,
        "m": res.m,
        "status": res.status.value,
        "exit_code": exit_code,
        "method": res.method.value,
        "reason": res.reason,
        "gamma": [list(r) for r in res.gamma],
        "attempts": [a.as_dict() for a in res.attempts],
        "invariants": [i.as_dict() for i in res.invariants],
        "rank_at_qd": res.rank_at_qd,
        "dependencies": list(res.dependencies),
        "characteristic_system": list(res.characteristic),
        "frobenius": res.frobenius.as_dict() if res.frobenius is not None else None,
        "comparison": res.comparison.as_dict() if res.comparison is not None else None,
        "written": res.written,
        "write_error": res.write_error,
    }


def invariants_text(res: InvariantsResult) -> str:
    """The plain-text report of a result."""
    out = [f"{res.system} ({res.path}): n = {res.n}, m = {res.m}"]
    out.append("Gamma(q) = G_perp M_d M^-1, up to a scalar factor:")
    for r in res.gamma:
        out.append(f"  [{', '.join(r)}]")
    for a in res.attempts:
        mark = "found" if a.succeeded else "not found"
        out.append(f"{a.method.heading}: {mark}")
        out.append(f"  {a.detail}")
    if res.invariants:
        out.append("invariants:")
        for i, inv in enumerate(res.invariants, start=1):
            out.append(f"  z{i} (gain {inv.gain}, {inv.function_class.value}) = {inv.text}")
            label = f"invariant {i} ({inv.gain}: {inv.text})"  # the model checks' own label
            for c in inv.checks:
                out.append(f"    {c.id}: {c.status.value}: {c.detail.replace(label, f'z{i}')}")
        if res.rank_at_qd is not None:
            ok = "functionally independent" if res.rank_at_qd == res.m else "NOT independent"
            out.append(f"rank of the gradients at q_d: {res.rank_at_qd} (m = {res.m}): {ok}")
        for d in res.dependencies:
            out.append(f"  {d}")
    if res.comparison is not None:
        cmp = res.comparison
        if cmp.same_functions is None:
            out.append("the file's invariants: not compared (free parameters, or not evaluable near q_d)")
        else:
            same = "functions of each other" if cmp.same_functions else "NOT functions of each other"
            out.append(
                f"the file's invariants and these are {same}: rank of d(z_given, z_derived)/dq"
                f" = {cmp.rank} at {cmp.points} seeded points near q_d"
            )
    if res.frobenius is not None:
        out.append(f"{InvMethod.NONE.heading}:")
        out.append(f"  Frobenius: {res.frobenius.detail}")
    if res.status in (InvStatus.NOT_FOUND, InvStatus.NOT_INTEGRABLE, InvStatus.DEPENDENT):
        left = "" if res.status is InvStatus.NOT_INTEGRABLE else " (what is left to solve)"
        out.append(f"characteristic system{left}:")
        out.extend(f"  {line}" for line in res.characteristic)
    verdict = {
        InvStatus.FOUND: "found",
        InvStatus.UNVERIFIED: "found, unverified",
        InvStatus.DEPENDENT: "inconclusive",
        InvStatus.NOT_FOUND: "no closed form found",
        InvStatus.NOT_INTEGRABLE: "fail",
    }[res.status]
    out.append(f"result: {verdict}: {res.reason}")
    if res.written is not None:
        out.append(f"wrote {res.written}")
    if res.write_error is not None:
        out.append(res.write_error)
    return "\n".join(out)
