"""The mechanical system: a system file interpreted as sympy objects.

This module owns the interpretation of a :class:`~idapbc_cli.model.spec.SystemSpec`:
parameters resolved in dependency order, every expression parsed (safely) into
sympy, ``G_perp`` computed when the file does not give one, and the test of
whether a value is a finite real number at ``q_d``.  A parameter, equilibrium
or gain value that is not a finite real number is a located error.  The model
checks of ``idapbc validate`` live in :mod:`idapbc_cli.analysis.model_checks`.

Expressions keep parameters as symbols; :meth:`System.ground` substitutes the
parameter values and ``q_d`` at the end, so that the same system serves a
single check (numbers) and a sweep (compiled functions of the parameters).
Numbers written in the file are exact rationals (``9.81`` is ``981/100``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import sympy as sp

from ..base.deadline import step
from ..base.errors import ExpressionError, Position, Problem, SpecError
from ..base.exact import defect, sign_of
from ..base.fmt import fmt_num, fmt_short
from ..base.reprs import short_repr
from . import expr as expr_mod
from .parts import MAX_GAIN, MAX_MAGNITUDE, Invariant, kv_beyond_range
from .spec import Matrix as SpecMatrix
from .spec import Scalar, SystemSpec, override_scalar

# ---------------------------------------------------------------------------
# The system
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class System:
    """A system file interpreted: sympy matrices in coordinates and parameter symbols."""

    spec: SystemSpec
    q: tuple[sp.Symbol, ...]
    p: tuple[sp.Symbol, ...]
    params: tuple[sp.Symbol, ...]
    param_values: dict[sp.Symbol, sp.Expr]
    free: tuple[sp.Symbol, ...]
    M: sp.Matrix
    V: sp.Expr
    G: sp.Matrix
    G_perp: sp.Matrix | None
    G_perp_given: bool
    Md: sp.Matrix | None
    Md_inv: sp.Matrix | None
    invariants: tuple[Invariant, ...]
    qd: tuple[sp.Expr, ...]
    gains: dict[str, sp.Expr] | None
    Kv: sp.Matrix | None
    J2: sp.Matrix | None
    Vdn: sp.Expr | None
    overrides: dict[str, str] = field(default_factory=dict)
    #: ``correction:`` of the file: None, ``"min-norm"`` or the explicit C (constants only);
    #: the entries' positions stay in ``spec.correction`` (docs/method.md, "The exactness correction").
    correction_spec: str | sp.Matrix | None = None

    def __repr__(self) -> str:
        """``System('pendubot', n=2, m=1, gains=('k',), path='systems/pendubot.yaml')``, at most 200 characters."""
        free = tuple(str(s) for s in self.free) or None
        return short_repr("System", [
            ("n", self.n), ("m", self.m), ("gains", self.gain_names), ("free", free),
            ("overrides", dict(self.overrides) or None), ("path", self.spec.path or None),
        ], lead=self.name)

    @property
    def name(self) -> str:
        """The ``name`` of the file."""
        return self.spec.name

    @property
    def n(self) -> int:
        """Number of configuration coordinates."""
        return len(self.q)

    @property
    def m(self) -> int:
        """Number of inputs (columns of G)."""
        return int(self.G.shape[1])

    @property
    def gain_names(self) -> tuple[str, ...]:
        """The distinct gain names, in the order of the invariants."""
        out: list[str] = []
        for inv in self.invariants:
            if inv.gain not in out:
                out.append(inv.gain)
        return tuple(out)

    def qd_subs(self) -> dict[sp.Symbol, sp.Expr]:
        """Substitution ``q -> q_d`` (with parameters still symbolic)."""
        return dict(zip(self.q, self.qd, strict=True))

    def qd_floats(self) -> tuple[float, ...]:
        """q_d with the parameter values, as floats (evaluated at 30 digits first)."""
        return tuple(float(sp.N(v.xreplace(self.param_values), 30)) for v in self.qd)

    def ground(self, e: sp.Expr | sp.Matrix, *, at_qd: bool = True) -> sp.Expr | sp.Matrix:
        """Substitute ``q_d`` (unless ``at_qd`` is False) and the parameter values."""
        if at_qd:
            e = e.xreplace(self.qd_subs())
        return e.xreplace(self.param_values)

    @classmethod
    def from_sympy(
        cls,
        q: Sequence[Any],
        M: Any,
        V: Any,
        G: Any,
        *,
        Md: Any = None,
        Md_inv: Any = None,
        invariants: Sequence[tuple[Any, str]] = (),
        qd: Mapping[Any, Any] | None = None,
        Kv: Any = None,
        J2: Any = None,
        G_perp: Any = None,
        Vdn: Any = None,
        params: Mapping[Any, Any] | None = None,
        p: Sequence[Any] | None = None,
        gains: Mapping[str, Any] | None = None,
        name: str = "system",
    ) -> System:
        """Build a System from sympy objects, without a system file.

        Parameters
        ----------
        q
            The coordinates: sympy Symbols or dynamic symbols ``q(t)``.
        M, V, G
            Inertia (n x n), potential energy and input matrix (n x m) in ``q``.
        Md, Md_inv
            The desired inertia or its inverse (exactly one).
        invariants
            ``(z_i(q), gain name)`` pairs: the invariants of (6) and their gains in (7).
        qd
            The equilibrium, coordinate -> value (default 0 for each coordinate).
        Kv, J2, G_perp, Vdn
            Damping gain (m x m), the J2 of (3) (in the momenta ``p``), the left
            annihilator of G (computed when not given) and a particular solution of (5).
        params
            Parameter symbols and their values (None leaves one free: symbolic mode).
        p
            The momenta symbols ``J2`` is written in (default ``p1 .. pn``).
        gains
            Gain values (numbers or sympy numbers), as the ``gains:`` of a file.
        name
            Shown in reports.

        Returns
        -------
        System
            Ready for :func:`idapbc_cli.api.check` (with ``G_perp`` filled in).

        Raises
        ------
        idapbc_cli.model.fromsympy.FromSympyError
            An argument is not a sympy expression or matrix, uses a symbol that is not
            a coordinate or a parameter, or contains an undefined function
            (:func:`idapbc_cli.model.fromsympy.system_fields` converts them).
        """
        from .fromsympy import system_fields

        fields = system_fields(
            q, M, V, G, Md=Md, Md_inv=Md_inv, invariants=invariants, qd=qd, Kv=Kv, J2=J2,
            G_perp=G_perp, Vdn=Vdn, params=params, p=p, gains=gains, name=name,
        )
        return with_annihilator(cls(**fields))

    def inertia_desired(self) -> sp.Matrix:
        """M_d(q) with parameters symbolic (inverting ``Md_inv`` when that was given)."""
        if self.Md is not None:
            return self.Md
        assert self.Md_inv is not None
        return self.Md_inv.inv()

    def inertia_desired_inv_at_qd(self) -> sp.Matrix:
        """M_d(q_d)^-1 grounded (numbers, or free-symbol expressions)."""
        if self.Md_inv is not None:
            return sp.Matrix(self.ground(self.Md_inv))
        return inverse(sp.Matrix(self.ground(self.Md)))

    def kv_at_qd(self) -> sp.Matrix:
        """The damping gain Kv, grounded and exact (identity when the file gives none).

        The one place Kv's default and its parameters are resolved; :meth:`kv_floats`
        is its float form.
        """
        return sp.eye(self.m) if self.Kv is None else sp.Matrix(self.ground(self.Kv))

    def kv_floats(self) -> Any:
        """:meth:`kv_at_qd` as an (m, m) float array (entries evaluated at 30 digits first)."""
        import numpy as np

        return np.array(self.kv_at_qd().evalf(30).tolist(), dtype=float).reshape(self.m, self.m)

    def inertia_desired_at_qd(self) -> sp.Matrix:
        """M_d(q_d) grounded."""
        if self.Md is not None:
            return sp.Matrix(self.ground(self.Md))
        return inverse(sp.Matrix(self.ground(self.Md_inv)))


def inverse(Mx: sp.Matrix) -> sp.Matrix:
    """Matrix inverse; with free symbols adj/det without simplification (sympy's
    default inverse simplifies and can take minutes on parameter expressions)."""
    if any(e.free_symbols for e in Mx):
        det = Mx.det(method="berkowitz")
        return Mx.adjugate(method="berkowitz") / det
    return Mx.inv()


# ---------------------------------------------------------------------------
# Building a System from a spec
# ---------------------------------------------------------------------------


class _Builder:
    def __init__(self, spec: SystemSpec, overrides: Mapping[str, str], label: str = "--set") -> None:
        self.spec = spec
        self.overrides = dict(overrides)
        self.label = label
        self.problems: list[Problem] = list(spec.problems)
        self.q = tuple(sp.Symbol(c, real=True) for c, _ in spec.coordinates)
        self.p = tuple(sp.Symbol(f"p{i + 1}", real=True) for i in range(len(self.q)))
        self.param_syms = {name: sp.Symbol(name, real=True) for name, _, _ in spec.parameters}
        self.deps: dict[str, set[str]] = {}

    def err(self, pos: Position | None, message: str) -> None:
        self.problems.append(Problem(message, pos))

    def parse(self, s: Scalar, names: Mapping[str, sp.Expr], what: str) -> sp.Expr | None:
        assert s.value is not None
        if s.is_number:
            return sp.Rational(s.value)
        try:
            return _parse_within(s, names)
        except ExpressionError as exc:
            self.err(_inside(s, exc.col_offset), f"{what}: {exc.message}")
            return None

    def by_value(
        self,
        s: Scalar,
        what: str,
        values: Mapping[sp.Symbol, sp.Expr],
        coords: Mapping[str, sp.Expr] | None,
        *,
        momenta: bool = False,
        at_qd: bool = False,
        undefined: list[ExpressionError] | None = None,
    ) -> sp.Expr | None:
        """Parse ``s`` again with the parameter values (and ``coords``) in place of symbols.

        Every limit of the parser (exponents, number sizes, tree size, arguments of
        exp) then holds for the resolved value, located in the text that breaks it.
        A value that is merely undefined (``1/q1`` at ``q_d = 0``) is left to the
        model checks, which report it at ``q_d``.  At ``q_d`` the value must also lie
        within :data:`MAX_MAGNITUDE`, so that the double-precision stages can use it.
        """
        if s.value is None or s.is_number:
            return sp.Rational(s.value) if s.value is not None else None
        names: dict[str, sp.Expr] = {n: values.get(x, x) for n, x in self.param_syms.items()}
        if coords is not None:
            names.update(coords)
        if momenta:
            names.update({str(x): x for x in self.p})
        try:
            e = _parse_within(s, names)
        except ExpressionError as exc:
            if not exc.undefined:
                self.err(_inside(s, exc.col_offset), f"{what}: {exc.message}")
            elif undefined is not None:
                undefined.append(exc)
            return None
        # Not at q_d: a value that is not real there is a failed model check, not an error.
        bad = _complex_constant(e) if undefined is None and not at_qd and e.free_symbols else None
        if bad is not None:
            self.err(s.pos, f"{what}: the constant {bad} is not real (with the parameter values)")
            return None
        if at_qd and not e.free_symbols:
            size = _magnitude(e)
            if size is not None and not size <= MAX_MAGNITUDE:
                self.err(
                    s.pos,
                    f"{what}: its value at q_d is out of range (|value| > {MAX_MAGNITUDE:.0e};"
                    " the numeric stages work in double precision)",
                )
                return None
            if _tiny_imaginary(e):
                imag = complex(sp.N(e, 30)).imag
                self.err(s.pos, f"{what}: its value is not real (imaginary part {imag:.1e})")
                return None
        return e

    def check_resolved(
        self,
        spec: SystemSpec,
        values: Mapping[sp.Symbol, sp.Expr],
        qd: Mapping[str, sp.Expr] | None,
    ) -> None:
        """Run :meth:`by_value` on every expression of the file (see there)."""
        coords = {str(x): x for x in self.q}
        items: list[tuple[Scalar, str, bool, bool]] = [(spec.V, "V", True, False)]
        for key in ("M", "G", "G_perp", "Md", "Md_inv", "Kv", "J2"):
            mx = getattr(spec, key)
            for i, row in enumerate(mx or ()):
                items += [(x, f"{key}[{i + 1},{j + 1}]", key != "Kv", key == "J2") for j, x in enumerate(row)]
        if spec.Vdn is not None:
            items.append((spec.Vdn, "Vdn", True, False))
        items += [(inv.expr, f"invariants[{i + 1}].expr", True, False) for i, inv in enumerate(spec.invariants)]
        for s, what, uses_q, momenta in items:
            if self.by_value(s, what, values, coords if uses_q else None, momenta=momenta) is None:
                continue
            if qd is not None and not momenta:
                self.by_value(s, what, values, dict(qd) if uses_q else None, at_qd=True)

    def value_of(
        self,
        s: Scalar,
        what: str,
        values: Mapping[sp.Symbol, sp.Expr],
        deps: Mapping[str, set[str]],
    ) -> sp.Expr | None:
        """The value of a constant (parameter, q_d entry, gain), or None when reported.

        It is parsed with the parameter values in place (see :meth:`by_value`).  When
        it is not a finite real number, the text parsed with symbols says why (the
        deadline of the job, :mod:`idapbc_cli.base.deadline`, ends a substitution that hangs).
        """
        problems = len(self.problems)
        undefined: list[ExpressionError] = []
        v = self.by_value(s, what, values, None, at_qd=True, undefined=undefined)
        if v is None and not undefined:
            return None if len(self.problems) > problems else v
        if v is not None and defect(v) is None:
            if not _tiny_imaginary(v):
                return v
            self.err(s.pos, f"{what} is not real (imaginary part {complex(sp.N(v, 30)).imag:.1e})")
            return None
        try:
            raw = _parse_within(s, self.names(coords=False))
            if not self.finite(raw, s, what, values, deps):
                return None
        except (ExpressionError, RecursionError):
            pass
        if undefined:
            self.err(_inside(s, undefined[0].col_offset), f"{what}: {undefined[0].message}")
        else:
            self.err(s.pos, f"{what} is not a finite real number")
        return None

    def set_note(self, used: set[str], deps: Mapping[str, set[str]]) -> str:
        """`` (with --set a=1, ...)`` for the overrides that ``used`` depends on (``label`` names them)."""
        seen: set[str] = set()
        stack = list(used)
        while stack:
            name = stack.pop()
            if name not in seen:
                seen.add(name)
                stack.extend(deps.get(name, ()))
        shown = [f"{self.label} {k}={v}" for k, v in self.overrides.items() if k in seen]
        return f" (with {', '.join(shown)})" if shown else ""

    def finite(
        self,
        e: sp.Expr,
        s: Scalar,
        what: str,
        values: Mapping[sp.Symbol, sp.Expr],
        deps: Mapping[str, set[str]],
    ) -> bool:
        """Report ``what`` at ``s`` unless ``e`` under the parameter ``values`` is finite and real."""
        bad = _undefined_reason(e, values)
        if bad is None:
            return True
        used = {str(x) for x in e.free_symbols} & set(deps)
        self.err(s.pos, f"{what} is {bad[0]}: {bad[1]}{self.set_note(used, deps)}")
        return False

    def names(self, *, coords: bool = True, momenta: bool = False) -> dict[str, sp.Expr]:
        out: dict[str, sp.Expr] = dict(self.param_syms)
        if coords:
            out.update({str(s): s for s in self.q})
        if momenta:
            out.update({str(s): s for s in self.p})
        return out

    def check_names(self) -> None:
        seen: dict[str, str] = {}
        for c, _ in self.spec.coordinates:
            seen[c] = "coordinate"
        for name, _, pos in self.spec.parameters:
            if name in seen:
                self.err(pos, f"parameter '{name}' has the same name as a {seen[name]}")
            seen[name] = "parameter"
        for i in range(len(self.q)):
            mom = f"p{i + 1}"
            if mom in seen:
                where = next((p for n, _, p in self.spec.parameters if n == mom), None)
                if where is None:
                    where = next((p for n, p in self.spec.coordinates if n == mom), None)
                self.err(where, f"'{mom}' is reserved for the momentum of coordinate {i + 1}")
        for inv in self.spec.invariants:
            if inv.gain in seen:
                self.err(inv.gain_pos, f"gain '{inv.gain}' has the same name as a {seen[inv.gain]}")

    def resolve_parameters(self) -> dict[sp.Symbol, sp.Expr]:
        """Parameter values in dependency order, each mistake reported once.

        A parameter whose text is wrong, that uses a coordinate, or whose value
        is not a finite real number (``1/(a1 + a2)`` with ``a2 = -a1``) is
        reported at its value and left out; parameters depending on it are not
        reported again.
        """
        entries: dict[str, tuple[Scalar, Position]] = {
            n: (s, p) for n, s, p in self.spec.parameters
        }
        for name, text in self.overrides.items():
            if name not in entries:
                near = [n for n in entries]
                hint = f" (parameters: {', '.join(near)})" if near else " (the file has no parameters)"
                self.err(None, f"{self.label} {name}: unknown parameter '{name}'{hint}")
                continue
            entries[name] = (override_scalar(name, text, self.label), entries[name][1])
        deps: dict[str, set[str]] = {}
        broken: set[str] = set()
        coord_names = {str(c) for c in self.q}
        for name, (s, _) in entries.items():
            deps[name] = set()
            if s.value is None or s.is_number:
                continue
            try:
                used = expr_mod.free_names(s.value)
            except ExpressionError as exc:
                self.err(_inside(s, exc.col_offset), f"parameter '{name}': {exc.message}")
                broken.add(name)
                continue
            bad = used & coord_names
            if bad:
                self.err(
                    s.pos,
                    f"parameter '{name}' uses coordinate '{sorted(bad)[0]}';"
                    " parameters must be constants",
                )
                broken.add(name)
            deps[name] = used & set(entries)
        self.deps = deps
        order = _toposort(deps)
        if isinstance(order, list) and order and order[0] == "__cycle__":
            cyc = " -> ".join(order[1:])
            first = order[1]
            self.err(entries[first][1], f"parameters form a cycle: {cyc}")
            return {}
        values: dict[sp.Symbol, sp.Expr] = {}
        for name in order:
            s, _ = entries[name]
            sym = self.param_syms[name]
            if name in broken:
                continue
            if s.value is None:
                values[sym] = sym
                continue
            if deps[name] & broken:
                broken.add(name)  # one of its inputs' mistakes is reported
                continue
            # Parsed with the values of the parameters it uses, so that every limit of the
            # parser (exponents, number sizes, tree size) holds for the resolved value.
            e = self.value_of(s, f"parameter '{name}'", values, deps)
            if e is None:
                broken.add(name)
                continue
            values[sym] = e
        return values

    def matrix(
        self, m: SpecMatrix | None, what: str, *, momenta: bool = False, coords: bool = True
    ) -> sp.Matrix | None:
        if m is None:
            return None
        names = self.names(coords=coords, momenta=momenta)
        rows = []
        ok = True
        for i, row in enumerate(m):
            out = []
            for j, s in enumerate(row):
                e = self.parse(s, names, f"{what}[{i + 1},{j + 1}]")
                ok = ok and e is not None
                out.append(e if e is not None else sp.S.Zero)
            rows.append(out)
        return sp.Matrix(rows) if ok else None


def _parse_within(s: Scalar, names: Mapping[str, sp.Expr]) -> sp.Expr:
    """Parse ``s`` with ``names`` (the sizes of numbers and trees are bounded in :mod:`idapbc_cli.model.expr`)."""
    assert s.value is not None
    try:
        return expr_mod.parse_expression(s.value, names, exact_decimals=True)
    except RecursionError:
        raise ExpressionError("the expression is nested too deeply to evaluate") from None


_MAY_LEAVE_REALS = (sp.log, sp.asin, sp.acos, sp.acosh, sp.atanh)


def _tiny_imaginary(x: sp.Expr) -> bool:
    """A constant with an imaginary part too small for :func:`defect` to call it not real
    (``(-2)**(1/10**20)``): the numeric stages would fail on it, so it is refused."""
    if x.free_symbols or x.is_Rational or defect(x) is not None:
        return False  # exact, or not real beyond the tolerance: the model checks say so
    try:
        return complex(sp.N(x, 30)).imag != 0
    except (ArithmeticError, ValueError, TypeError):
        return False


def _complex_constant(e: sp.Expr) -> str | None:
    """A constant subexpression of ``e`` that is not real (the language has no complex
    numbers, so one is a mistake in the file, such as ``sqrt(a**2 - 9/16)`` for a tiny
    ``a``), shortened for a message; None when there is none."""
    stack = [e]
    while stack:
        x = stack.pop()
        if x.free_symbols:
            if x.is_Mul:  # the constant factor as one number: I*sqrt(7)/4, not I
                const = [a for a in x.args if not a.free_symbols]
                stack.extend(a for a in x.args if a.free_symbols)
                if const:
                    stack.append(sp.Mul(*const))
            else:
                stack.extend(x.args)
            continue
        suspect = x.has(sp.I) or any(
            (a.is_Pow and not a.exp.is_integer) or isinstance(a, _MAY_LEAVE_REALS)
            for a in sp.preorder_traversal(x)
        )
        if suspect and (defect(x) == "not real" or _tiny_imaginary(x)):
            text = str(x)
            return text if len(text) <= 40 else f"{text[:37]}... = {fmt_num(x, 4)}"
    return None


def _magnitude(e: sp.Expr) -> float | None:
    """|e| for a constant expression (inf when it overflows; None when not a number)."""
    try:
        return abs(complex(sp.N(e, 15)))
    except OverflowError:
        return float("inf")
    except (ArithmeticError, ValueError, TypeError):
        return None


def _inside(s: Scalar, col_offset: int) -> Position:
    """Where column ``col_offset`` of the scalar's text is (its start when it spans lines)."""
    return s.text_pos.shifted(col_offset) if s.single_line else s.pos


def _toposort(deps: Mapping[str, set[str]]) -> list[str]:
    """Dependency order; on a cycle returns ``["__cycle__", a, b, ..., a]``.

    Iterative (an explicit stack), so that long chains of parameters do not
    exhaust Python's recursion limit.
    """
    order: list[str] = []
    state: dict[str, int] = {}
    for root in deps:
        if root in state:
            continue
        state[root] = 1
        path = [root]
        todo = [iter(sorted(deps[root]))]
        while todo:
            d = next(todo[-1], None)
            if d is None:
                todo.pop()
                done = path.pop()
                state[done] = 2
                order.append(done)
                continue
            if state.get(d) == 1:
                return ["__cycle__", *path[path.index(d) :], d]
            if d not in state:
                state[d] = 1
                path.append(d)
                todo.append(iter(sorted(deps[d])))
    return order


def annihilator(G: sp.Matrix) -> sp.Matrix:
    """A full-rank left annihilator G_perp of G ((n-m) x n, G_perp G = 0).

    For n - m = 1 it is the generalised cross product (signed maximal minors),
    which has no denominators; otherwise sympy's null space of G^T.
    """
    n, m = G.shape
    if n - m == 1:
        row = []
        for j in range(n):
            minor = G.copy()
            minor.row_del(j)
            row.append(sp.expand((-1) ** j * minor.det()))
        return sp.Matrix([row])
    basis = G.T.nullspace(simplify=True)
    return sp.Matrix.vstack(*[b.T for b in basis]) if basis else sp.zeros(0, n)


def _in_file_order(problems: list[Problem]) -> list[Problem]:
    """Problems sorted by position (command-line ones, without a file position, first)."""

    def key(p: Problem) -> tuple[int, str, int, int]:
        if p.position is None:
            return (0, "", 0, 0)
        return (1 if not p.position.file.startswith("<") else 0, p.position.file, p.position.line, p.position.col)

    return sorted(problems, key=key)


def _check_correction(
    b: _Builder, spec: SystemSpec, C: sp.MatrixBase, g_shape: tuple[int, int], values: Mapping[sp.Symbol, sp.Expr]
) -> None:
    """An explicit ``correction:`` C is m x n and real (docs/method.md, "The exactness correction").

    Checked where the file is built, so that every command refuses it alike (exit 2 at
    the value's position): a C of the wrong shape or with a complex entry (``sqrt(-1)``,
    ``asin(2)``) is not a correction of this system whatever the model checks say.
    Whether C makes J_C symmetric at q_d stays the model check ``correction``.
    """
    n, m = g_shape
    if C.shape != (m, n):
        b.err(
            spec.correction_pos,
            f"correction: C must be {m} x {n} (one row per input, one column per coordinate), got"
            f" {C.shape[0]} x {C.shape[1]}; write it as a list of rows, e.g. [[...]]",
        )
        return
    assert isinstance(spec.correction, tuple)
    for i in range(m):
        for j in range(n):
            e = C[i, j].xreplace(dict(values))
            if e.free_symbols:
                continue  # symbolic mode: judged once the parameters have values
            try:
                z = complex(sp.N(e, 30))
            except (TypeError, ValueError):
                z = complex(math.nan)
            if z.imag != 0 or not math.isfinite(z.real):
                b.err(
                    spec.correction[i][j].pos,
                    f"correction[{i + 1},{j + 1}]: {spec.correction[i][j].value} = {sp.N(e, 6)}"
                    " is not a finite real number",
                )


def build_system(spec: SystemSpec, overrides: Mapping[str, str] | None = None, *, label: str = "--set") -> System:
    """Interpret a spec: resolve parameters and parse every expression.

    Parameters
    ----------
    spec
        The located raw file.
    overrides
        ``--set NAME=VALUE`` pairs: parameter name to expression text.
    label
        Where the overrides came from, for messages: ``--set`` (the CLI), ``set`` (``ip.load``).

    Raises
    ------
    SpecError
        With every problem found (unknown names, bad expressions, cycles).
    """
    step("loading")
    b = _Builder(spec, overrides or {}, label)
    b.check_names()
    values = b.resolve_parameters()
    V = b.parse(spec.V, b.names(), "V")
    M = b.matrix(spec.M, "M")
    G = b.matrix(spec.G, "G")
    G_perp = b.matrix(spec.G_perp, "G_perp")
    Md = b.matrix(spec.Md, "Md")
    Md_inv = b.matrix(spec.Md_inv, "Md_inv")
    Kv = b.matrix(spec.Kv, "Kv", coords=False)
    J2 = b.matrix(spec.J2, "J2", momenta=True)
    Vdn = b.parse(spec.Vdn, b.names(), "Vdn") if spec.Vdn is not None else None
    corr_spec = spec.correction
    correction: str | sp.Matrix | None = (
        b.matrix(corr_spec, "correction", coords=False) if isinstance(corr_spec, tuple) else corr_spec
    )
    if isinstance(correction, sp.MatrixBase) and G is not None:
        _check_correction(b, spec, correction, (G.shape[0], G.shape[1]), values)
    invariants: list[Invariant] = []
    for i, inv in enumerate(spec.invariants):
        z = b.parse(inv.expr, b.names(), f"invariants[{i + 1}].expr")
        if z is not None:
            invariants.append(Invariant(z, inv.gain, inv.expr.value or "", inv.pos))
    coord_names = [c for c, _ in spec.coordinates]
    qd_map: dict[str, sp.Expr] = {}
    qd_values: dict[str, sp.Expr] = {}
    for name, s, pos in spec.equilibrium:
        if name not in coord_names:
            b.err(pos, f"equilibrium: '{name}' is not a coordinate (coordinates: {', '.join(coord_names)})")
            continue
        e = b.parse(s, b.names(coords=False), f"equilibrium '{name}'")
        v = b.value_of(s, f"equilibrium '{name}'", values, b.deps) if e is not None else None
        if e is not None and v is not None:
            qd_map[name] = e
            qd_values[name] = v
    # From the names the file gives, whatever else is wrong; a name that is not a
    # coordinate is most likely the missing one misspelled, and reported as such.
    given = {name for name, _, _ in spec.equilibrium}
    missing = [c for c in coord_names if c not in given]
    if missing and given <= set(coord_names) and "equilibrium" in spec.key_pos:
        b.err(spec.key_pos["equilibrium"], f"equilibrium: no value for {', '.join(missing)}")
    gains: dict[str, sp.Expr] | None = None
    gain_names = {inv.gain for inv in spec.invariants}
    if spec.gains is not None:
        gains = {}
        for name, s, pos in spec.gains:
            if name not in gain_names:
                b.err(
                    pos,
                    f"gains: '{name}' is not the gain of any invariant"
                    f" (gains: {', '.join(sorted(gain_names))})",
                )
                continue
            e = b.parse(s, b.names(coords=False), f"gains '{name}'")
            v = b.value_of(s, f"gains '{name}'", values, b.deps) if e is not None else None
            if e is None or v is None:
                continue
            if not v.free_symbols and sign_of(v) != 1:
                b.err(s.pos, f"gains '{name}': {v} is not positive; the gains k_i of V_dh (7) must be positive")
                continue
            if not v.free_symbols and not abs(v) <= MAX_GAIN:
                b.err(s.pos, f"gains '{name}': {fmt_num(v)} is out of range (the limit is {MAX_GAIN:.0e})")
                continue
            gains[name] = e
    # The limits again for the resolved values: every expression with the parameter values
    # substituted (coordinates symbolic), then at q_d (when q_d is known).
    if not b.problems:
        b.check_resolved(spec, values, qd_values if len(qd_values) == len(coord_names) else None)
    if Kv is not None and spec.Kv is not None and not b.problems:
        for i, j, v in kv_beyond_range(Kv, values):
            b.err(
                spec.Kv[i][j].pos,
                f"Kv[{i + 1},{j + 1}]: {fmt_short(v)} is out of range (the limit is {MAX_GAIN:.0e}, as for the gains)",
            )
    if b.problems:
        raise SpecError(_in_file_order(b.problems))
    assert V is not None and M is not None and G is not None
    return System(
        spec=spec,
        q=b.q,
        p=b.p,
        params=tuple(b.param_syms.values()),
        param_values=values,
        free=tuple(s for s, v in values.items() if v == s),
        M=M,
        V=V,
        G=G,
        G_perp=G_perp,
        G_perp_given=G_perp is not None,
        Md=Md,
        Md_inv=Md_inv,
        invariants=tuple(invariants),
        qd=tuple(qd_map.get(c, sp.S.Zero) for c in coord_names),
        gains=gains,
        Kv=Kv,
        J2=J2,
        Vdn=Vdn,
        overrides=dict(overrides or {}),
        correction_spec=correction,
    )


def with_annihilator(system: System) -> System:
    """Return ``system`` with ``G_perp`` filled in (computed when the file had none)."""
    if system.G_perp is not None:
        return system
    import dataclasses

    return dataclasses.replace(system, G_perp=annihilator(system.G))


# ---------------------------------------------------------------------------
# Values that are not finite and real
# ---------------------------------------------------------------------------


def _undefined_reason(
    raw: sp.Expr, subs: Mapping[sp.Symbol, sp.Expr]
) -> tuple[str, str] | None:
    """``(kind, why)`` when ``raw`` under ``subs`` is not a finite real number, else None.

    ``kind`` is ``"not finite"`` or ``"not real"``; ``why`` names the innermost
    operation that fails (``"division by zero"``, ``"log(0)"``, ``"square root
    of a negative number"``, ``"tan(pi/2) is infinite"``, ...).
    """
    what = defect(raw.xreplace(subs))
    if what is None:
        return None
    kind = "not real" if what == "not real" else "not finite"
    return kind, _why_undefined(raw, subs, what)


def _why_undefined(raw: sp.Expr, subs: Mapping[sp.Symbol, sp.Expr], fallback: str) -> str:
    # Post-order: the first subexpression without a finite real value has good arguments.
    for sub in sp.postorder_traversal(raw):
        if not isinstance(sub, sp.Expr) or not sub.args:
            continue
        what = defect(sub.xreplace(subs))
        if what is None:
            continue
        args = [a.xreplace(subs) for a in sub.args]
        if sub.is_Pow:
            base, ex = args
            if ex.is_negative and base.is_zero:
                return "division by zero"
            if base.is_negative and not ex.is_integer:
                if abs(ex) == sp.Rational(1, 2):
                    return "square root of a negative number"
                return "non-integer power of a negative number"
        if isinstance(sub, sp.log):
            return "log(0)" if args[0].is_zero else "log of a negative number"
        if isinstance(sub, sp.Function):
            shown = ", ".join(str(a) for a in args)
            return f"{sub.func.__name__}({shown}) is {what}"
        return what
    return fallback


def _full_subs(s: System) -> dict[sp.Symbol, sp.Expr]:
    """``q -> q_d`` and the parameter values in one substitution (what ``ground`` does)."""
    out: dict[sp.Symbol, sp.Expr] = {
        q: v.xreplace(s.param_values) for q, v in zip(s.q, s.qd, strict=True)
    }
    out.update(s.param_values)
    return out


def matrix_entries(name: str, Mx: sp.Matrix) -> list[tuple[str, sp.Expr]]:
    return [
        (f"{name}[{i + 1},{j + 1}]", Mx[i, j]) for i in range(Mx.shape[0]) for j in range(Mx.shape[1])
    ]


def undefined_at_qd(s: System, items: Sequence[tuple[str, sp.Expr]]) -> str | None:
    """"X is not defined at q_d (why)" for the first of ``items`` without a finite real value."""
    subs = _full_subs(s)
    for label, raw in items:
        bad = _undefined_reason(raw, subs)
        if bad is not None:
            state = "not real" if bad[0] == "not real" else "not defined"
            return f"{label} is {state} at q_d ({bad[1]})"
    return None


def real_value(v: sp.Expr) -> float:
    """The real part of a grounded number (finite and real by :func:`defect`)."""
    return complex(sp.N(v, 30)).real


