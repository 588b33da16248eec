"""The mechanical system and its model checks.

This module owns the interpretation of a :class:`~idapbc_cli.spec.SystemSpec`:
parameters resolved in dependency order, every expression parsed (safely) into
sympy, ``G_perp`` computed when the file does not give one, and the model
checks of ``idapbc validate`` (dimensions, symmetry, positive definiteness,
ranks, the equilibrium and the homogeneous PDE (6) for each invariant).
A parameter, equilibrium or gain value that is not a finite real number is a
located error; a matrix entry or expression that is not defined (or not real)
at ``q_d`` is a failed check naming it, never an exception.  Residuals are
decided by 30-digit values at seeded points near ``q_d`` unless free
parameters remain in them (then ``simplify`` under a time budget).

Expressions keep parameters as symbols; :meth:`System.ground` substitutes the
parameter values and ``q_d`` at the end, so that the same system serves a
single check (numbers) and a sweep (compiled functions of the parameters).
Numbers written in the file are exact rationals (``9.81`` is ``981/100``).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import sympy as sp

from . import expr as expr_mod
from .errors import ExpressionError, Position, Problem, SpecError
from .exact import defect, eigenvalues_at, fmt_num, positive_definite, sign_of, time_budget
from .spec import Matrix as SpecMatrix
from .spec import Scalar, SystemSpec, override_scalar

# ---------------------------------------------------------------------------
# Results
# ---------------------------------------------------------------------------


class CheckStatus(StrEnum):
    """Outcome of one model check."""

    PASS = "pass"
    FAIL = "fail"
    SKIP = "skip"
    UNDECIDED = "undecided"
    WARN = "warn"  # decided, informative, not a failure (e.g. (4) without J2)


@dataclass(frozen=True)
class Check:
    """One model check: a stable ``id``, a status and a one-line detail."""

    id: str
    status: CheckStatus
    detail: str

    @property
    def ok(self) -> bool | None:
        """True/False for pass/fail, None when skipped or undecided."""
        if self.status is CheckStatus.PASS:
            return True
        if self.status is CheckStatus.FAIL:
            return False
        return None

    def as_dict(self) -> dict[str, object]:
        """JSON form ``{id, ok, status, detail}``."""
        return {"id": self.id, "ok": self.ok, "status": self.status.value, "detail": self.detail}


@dataclass(frozen=True)
class Invariant:
    """One invariant z_i(q) of PDE (6) and the gain of its term in (7)."""

    expr: sp.Expr
    gain: str
    text: str
    pos: Position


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

    @property
    def gain_symbols(self) -> dict[str, sp.Symbol]:
        """A positive symbol per gain name."""
        return {g: sp.Symbol(g, positive=True) for g in self.gain_names}

    def qd_subs(self) -> dict[sp.Symbol, sp.Expr]:
        """Substitution ``q -> q_d`` (with parameters still symbolic)."""
        return dict(zip(self.q, self.qd, strict=True))

    def ground(self, e: sp.Expr | sp.Matrix, *, at_qd: bool = True) -> sp.Expr | sp.Matrix:
        """Substitute ``q_d`` (unless ``at_qd`` is False) and the parameter values."""
        if at_qd:
            e = e.xreplace(self.qd_subs())
        return e.xreplace(self.param_values)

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
    def __init__(self, spec: SystemSpec, overrides: Mapping[str, str]) -> None:
        self.spec = spec
        self.overrides = dict(overrides)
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
            return expr_mod.parse_expression(s.value, names, exact_decimals=True)
        except ExpressionError as exc:
            self.err(_inside(s, exc.col_offset), f"{what}: {exc.message}")
            return None

    def set_note(self, used: set[str], deps: Mapping[str, set[str]]) -> str:
        """`` (with --set a=1, ...)`` for the overrides that ``used`` depends on."""
        seen: set[str] = set()
        stack = list(used)
        while stack:
            name = stack.pop()
            if name not in seen:
                seen.add(name)
                stack.extend(deps.get(name, ()))
        shown = [f"--set {k}={v}" for k, v in self.overrides.items() if k in seen]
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
                self.err(None, f"--set {name}: unknown parameter '{name}'{hint}")
                continue
            entries[name] = (override_scalar(name, text), entries[name][1])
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
            e = self.parse(s, self.names(coords=False), f"parameter '{name}'")
            if e is None or deps[name] & broken:
                broken.add(name)  # its own mistake, or one of its inputs', is reported
                continue
            if not self.finite(e, s, f"parameter '{name}'", values, deps):
                broken.add(name)
                continue
            values[sym] = e.xreplace(values)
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


def _inside(s: Scalar, col_offset: int) -> Position:
    """Where column ``col_offset`` of the scalar's text is (its start when it spans lines)."""
    return s.text_pos.shifted(col_offset) if s.single_line else s.pos


def _toposort(deps: Mapping[str, set[str]]) -> list[str]:
    """Dependency order; on a cycle returns ``["__cycle__", a, b, ..., a]``."""
    order: list[str] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for d in sorted(deps[n]):
            if state.get(d) == 1:
                return stack[stack.index(d) :] + [d]
            if d not in state:
                cyc = visit(d)
                if cyc:
                    return cyc
        stack.pop()
        state[n] = 2
        order.append(n)
        return None

    for n in deps:
        if n not in state:
            cyc = visit(n)
            if cyc:
                return ["__cycle__", *cyc]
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


def build_system(spec: SystemSpec, overrides: Mapping[str, str] | None = None) -> System:
    """Interpret a spec: resolve parameters and parse every expression.

    Parameters
    ----------
    spec
        The located raw file.
    overrides
        ``--set NAME=VALUE`` pairs: parameter name to expression text.

    Raises
    ------
    SpecError
        With every problem found (unknown names, bad expressions, cycles).
    """
    b = _Builder(spec, overrides or {})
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
    invariants: list[Invariant] = []
    for i, inv in enumerate(spec.invariants):
        z = b.parse(inv.expr, b.names(), f"invariants[{i + 1}].expr")
        if z is not None:
            invariants.append(Invariant(z, inv.gain, inv.expr.value or "", inv.pos))
    coord_names = [c for c, _ in spec.coordinates]
    qd_map: dict[str, sp.Expr] = {}
    for name, s, pos in spec.equilibrium:
        if name not in coord_names:
            b.err(pos, f"equilibrium: '{name}' is not a coordinate (coordinates: {', '.join(coord_names)})")
            continue
        e = b.parse(s, b.names(coords=False), f"equilibrium '{name}'")
        if e is not None and b.finite(e, s, f"equilibrium '{name}'", values, b.deps):
            qd_map[name] = e
    # From the names the file gives, whatever else is wrong; a name that is not a
    # coordinate is most likely the missing one misspelled, and reported as such.
    given = {name for name, _, _ in spec.equilibrium}
    missing = [c for c in coord_names if c not in given]
    if missing and given <= set(coord_names):
        b.err(spec.key_pos.get("equilibrium"), f"equilibrium: no value for {', '.join(missing)}")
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
            if e is not None and b.finite(e, s, f"gains '{name}'", values, b.deps):
                gains[name] = e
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


def _entries(name: str, Mx: sp.Matrix) -> list[tuple[str, sp.Expr]]:
    return [
        (f"{name}[{i + 1},{j + 1}]", Mx[i, j]) for i in range(Mx.shape[0]) for j in range(Mx.shape[1])
    ]


def _undefined_at_qd(s: System, items: Sequence[tuple[str, sp.Expr]]) -> str | None:
    """"X is not defined at q_d (why)" for the first of ``items`` without a finite real value."""
    subs = _full_subs(s)
    for label, raw in items:
        bad = _undefined_reason(raw, subs)
        if bad is not None:
            state = "not real" if bad[0] == "not real" else "not defined"
            return f"{label} is {state} at q_d ({bad[1]})"
    return None


def _real(v: sp.Expr) -> float:
    """The real part of a grounded number (finite and real by :func:`defect`)."""
    return complex(sp.N(v, 30)).real


# ---------------------------------------------------------------------------
# Model checks
# ---------------------------------------------------------------------------


def _is_zero_symbolic(e: sp.Expr, budget: float) -> bool | None:
    """True if ``e`` simplifies to 0 within ``budget`` seconds, None if undecided."""
    e = sp.expand(e)
    if e == 0:
        return True
    with time_budget(budget) as enforced:
        if not enforced:
            return None
        try:
            return bool(sp.simplify(e) == 0) or None
        except TimeoutError:
            return None
        except Exception:  # noqa: BLE001 - sympy internals; treat as undecided
            return None


def _free_params(s: System, exprs: Iterable[sp.Expr]) -> set[sp.Basic]:
    """Parameter symbols left in grounded ``exprs``, or in ``q_d`` (sampling needs it)."""
    qp = set(s.q) | set(s.p)
    out: set[sp.Basic] = set()
    for e in exprs:
        out |= e.free_symbols - qp
    for v in s.qd:
        out |= v.xreplace(s.param_values).free_symbols
    return out


def _numeric_sampler(
    exprs: Sequence[sp.Expr], syms: Sequence[sp.Symbol]
) -> Callable[[Sequence[float]], list[complex]]:
    fn = sp.lambdify(list(syms), list(exprs), modules="mpmath")

    def call(point: Sequence[float]) -> list[complex]:
        import mpmath

        with mpmath.workdps(30):
            vals = fn(*[mpmath.mpf(x) for x in point])
            return [complex(v) for v in vals]

    return call


def _qd_floats(s: System) -> list[float]:
    return [_real(v) for v in s.ground(sp.Matrix(s.qd), at_qd=False)]


def _points_near_qd(s: System, seed: int) -> Iterator[list[float]]:
    """q_d itself, then seeded points within 0.3 of q_d in each coordinate."""
    qd = _qd_floats(s)
    rng = random.Random(seed)
    yield list(qd)
    while True:
        yield [x + rng.uniform(-0.3, 0.3) for x in qd]


@dataclass(frozen=True)
class _Sampled:
    """The worst relative residual over the points where it could be evaluated."""

    worst: float
    where: tuple[float, ...]
    values: tuple[complex, ...]  # the residual entries at ``where``
    used: int


def _sampled_residual(
    s: System, residual: Sequence[sp.Expr], scale: sp.Expr, *, points: int, seed: int
) -> _Sampled:
    """``max |residual| / |scale|`` at 30 digits over seeded points near q_d.

    Points where an entry cannot be evaluated, is not finite or is not real
    (outside the domain of the model) are skipped; at most ``10 * points`` are
    tried to find ``points`` usable ones.  No free parameter may remain.
    """
    try:
        fn = _numeric_sampler([*residual, scale], s.q)
    except Exception:  # noqa: BLE001 - lambdify cannot translate it: nothing evaluated
        return _Sampled(0.0, (), (), 0)
    worst, used = 0.0, 0
    where: tuple[float, ...] = ()
    at: tuple[complex, ...] = ()
    for tries, pt in enumerate(_points_near_qd(s, seed)):
        if used >= points or tries >= 10 * points:
            break
        try:
            vals = fn(pt)
        except (ZeroDivisionError, ValueError, TypeError, OverflowError):
            continue
        if any(not math.isfinite(abs(v)) or abs(v.imag) > 1e-20 * (1 + abs(v.real)) for v in vals):
            continue
        r = max((abs(v) for v in vals[:-1]), default=0.0) / (abs(vals[-1]) or 1.0)
        used += 1
        if r > worst or not where:
            worst, where, at = r, tuple(pt), tuple(vals[:-1])
    return _Sampled(worst, where, at, used)


def _fmt_eigs(Mx: sp.Matrix) -> str:
    return ", ".join(fmt_num(x, 4) for x in eigenvalues_at(Mx))


def _sym_zero(Mx: sp.Matrix) -> bool:
    return all(sp.expand(e) == 0 for e in Mx)


def _norm(Mx: sp.Matrix) -> sp.Expr:
    return sp.sqrt(sum(e**2 for e in Mx))


def run_checks(system: System, *, symbolic_budget: float = 0.5, points: int = 12) -> list[Check]:
    """Run the model checks of ``idapbc validate`` on a built system.

    Parameters
    ----------
    system
        The system (``G_perp`` is computed when absent).
    symbolic_budget
        Seconds allowed to ``sympy.simplify`` per residual when free parameters
        remain; without them residuals are evaluated at seeded points near
        ``q_d`` (30 digits), so that the outcome does not depend on the load of
        the machine.
    points
        Number of random points for the numeric residual checks.

    Returns
    -------
    list of Check
        In a stable order: dimensions, symmetry, M_pd, Md_pd, G_rank, G_perp,
        equilibrium, then ``pde`` and ``invariant_gradient`` per invariant.  A
        value that is not defined (or not real) at ``q_d`` is a failed check
        naming it, never an exception.
    """
    s = system
    n, m = s.n, s.m
    checks: list[Check] = []

    def add(cid: str, status: CheckStatus, detail: str) -> None:
        checks.append(Check(cid, status, detail))

    # -- dimensions ---------------------------------------------------------
    problems = []
    Md_any = s.Md if s.Md is not None else s.Md_inv
    md_name = "Md" if s.Md is not None else "Md_inv"
    if s.M.shape != (n, n):
        problems.append(f"M is {s.M.shape[0]}x{s.M.shape[1]}, expected {n}x{n}")
    if Md_any is not None and Md_any.shape != (n, n):
        problems.append(f"{md_name} is {Md_any.shape[0]}x{Md_any.shape[1]}, expected {n}x{n}")
    if s.G.shape[0] != n:
        problems.append(f"G has {s.G.shape[0]} rows, expected {n} (one per coordinate)")
    elif not 1 <= m <= n:
        problems.append(f"G has {m} columns, expected between 1 and {n}")
    elif m == n:
        problems.append(f"G is {n}x{m}: the system is fully actuated, nothing to shape")
    if s.G_perp is not None and s.G.shape[0] == n and s.G_perp.shape != (n - m, n):
        problems.append(f"G_perp is {s.G_perp.shape[0]}x{s.G_perp.shape[1]}, expected {n - m}x{n}")
    if s.Kv is not None and s.Kv.shape != (m, m):
        problems.append(f"Kv is {s.Kv.shape[0]}x{s.Kv.shape[1]}, expected {m}x{m}")
    if s.J2 is not None and s.J2.shape != (n, n):
        problems.append(f"J2 is {s.J2.shape[0]}x{s.J2.shape[1]}, expected {n}x{n}")
    if problems:
        add("dimensions", CheckStatus.FAIL, "; ".join(problems))
        for cid in ("symmetry", "M_pd", "Md_pd", "G_rank", "G_perp", "equilibrium"):
            add(cid, CheckStatus.SKIP, "skipped: dimensions do not match")
        return checks
    add("dimensions", CheckStatus.PASS, f"n = {n}, m = {m}, {len(s.invariants)} invariant(s)")

    s = with_annihilator(s)
    assert s.G_perp is not None and Md_any is not None
    pv = s.param_values

    # -- symmetry -----------------------------------------------------------
    asym = []
    for label, Mx in (("M", s.M), (md_name, Md_any)):
        for i in range(n):
            for j in range(i + 1, n):
                if sp.expand(Mx[i, j] - Mx[j, i]) != 0:
                    asym.append(f"{label}[{i + 1},{j + 1}] = {Mx[i, j]} but {label}[{j + 1},{i + 1}] = {Mx[j, i]}")
    if s.J2 is not None and not _sym_zero(s.J2 + s.J2.T):
        asym.append("J2 is not skew-symmetric")
    if asym:
        add("symmetry", CheckStatus.FAIL, asym[0] + (f" (and {len(asym) - 1} more)" if len(asym) > 1 else ""))
    else:
        add("symmetry", CheckStatus.PASS, f"M and {md_name} are symmetric")

    # -- positive definiteness at q_d ----------------------------------------
    def pd_check(cid: str, label: str, name: str, raw: sp.Matrix) -> None:
        bad = _undefined_at_qd(s, _entries(name, raw))
        if bad is not None:
            add(cid, CheckStatus.FAIL, bad)
            return
        g = sp.Matrix(s.ground((raw + raw.T) / 2 if name == "Kv" else raw))
        res = positive_definite(g)
        symbolic = any(e.free_symbols for e in g)
        if res is None:
            add(cid, CheckStatus.UNDECIDED, f"{label} at q_d depends on free parameters; sign undecided")
        elif res:
            how = "leading principal minors are positive" if symbolic else f"eigenvalues {_fmt_eigs(g)}"
            add(cid, CheckStatus.PASS, f"{label} is positive definite at q_d: {how}")
        else:
            how = (
                f"its [1,1] entry {_short_expr(g[0, 0])} is not positive"
                if symbolic
                else f"eigenvalues {_fmt_eigs(g)}"
            )
            add(cid, CheckStatus.FAIL, f"{label} is not positive definite at q_d: {how}")

    pd_check("M_pd", "M", "M", s.M)
    pd_check("Md_pd", "M_d" if s.Md is not None else "M_d^-1", md_name, Md_any)
    if s.Kv is not None:
        pd_check("Kv_pd", "Kv", "Kv", s.Kv)

    # -- G rank and G_perp ---------------------------------------------------
    bad = _undefined_at_qd(s, _entries("G", s.G))
    if bad is not None:
        add("G_rank", CheckStatus.FAIL, bad)
    else:
        rank_G = sp.Matrix(s.ground(s.G)).rank(simplify=True)
        if rank_G == m:
            add("G_rank", CheckStatus.PASS, f"G has rank {m} at q_d")
        else:
            add("G_rank", CheckStatus.FAIL, f"G has rank {rank_G} at q_d, expected {m}")
    add(*_g_perp_check(s, symbolic_budget, points))

    # -- equilibrium -----------------------------------------------------------
    gradV = sp.Matrix([sp.diff(s.V, x) for x in s.q])
    bad = _undefined_at_qd(s, [("V", s.V), *((f"dV/d{x}", d) for x, d in zip(s.q, gradV, strict=True))])
    at = list(s.ground(s.G_perp * gradV))
    if bad is None and any(defect(v) for v in at):
        bad = "G_perp grad V is not defined at q_d (G_perp is not)"
    if bad is not None:
        add("equilibrium", CheckStatus.FAIL, bad)
    else:
        scale = max([1.0] + [abs(_real(v)) for v in s.ground(gradV) if not v.free_symbols])
        signs = [sign_of(v, scale) for v in at]
        if any(sg is None for sg in signs):
            add("equilibrium", CheckStatus.UNDECIDED, "G_perp grad V at q_d depends on free parameters")
        elif all(sg == 0 for sg in signs):
            add("equilibrium", CheckStatus.PASS, "q_d is assignable: G_perp grad V = 0 at q_d")
        else:
            shown = ", ".join(fmt_num(v) for v in at)
            add("equilibrium", CheckStatus.FAIL, f"q_d is not an assignable equilibrium: G_perp grad V = ({shown}) at q_d, expected 0")

    # -- PDE (6) per invariant ------------------------------------------------
    # Residual up to nonzero scalar factors: G_perp adj(Md^-1) adj(M) grad z, or with Md given.
    left = s.G_perp * (s.Md if s.Md is not None else s.Md_inv.adjugate()) * s.M.adjugate()  # type: ignore[union-attr]
    for i, inv in enumerate(s.invariants):
        label = f"invariant {i + 1} ({inv.gain}: {inv.text})"
        grad = sp.Matrix([sp.diff(inv.expr, x) for x in s.q])
        residual = list(left * grad)
        checks.append(_pde_check(s, label, residual, left, grad, symbolic_budget, points))
        bad = _undefined_at_qd(s, [("z", inv.expr), *((f"dz/d{x}", d) for x, d in zip(s.q, grad, strict=True))])
        if bad is not None:
            add("invariant_gradient", CheckStatus.FAIL, f"{label}: {bad}")
            continue
        gq = [sign_of(v) for v in s.ground(grad)]
        # One entry known to be nonzero settles it, whatever free parameters the others hold.
        if any(v is None for v in gq) and not any(v for v in gq):
            add("invariant_gradient", CheckStatus.UNDECIDED, f"{label}: grad z at q_d depends on free parameters")
        elif all(v == 0 for v in gq):
            add("invariant_gradient", CheckStatus.FAIL, f"{label}: grad z is zero at q_d, so its term adds nothing to (8)")
        else:
            shown = ", ".join(fmt_num(v) for v in s.ground(grad))
            add("invariant_gradient", CheckStatus.PASS, f"{label}: grad z(q_d) = ({shown})")
    # -- full PDE (5) with a particular solution, and the kinetic PDE (4) -------
    if s.Vdn is not None:
        checks.append(_pde5_check(s, gradV.xreplace(pv), points))
    checks.append(kinetic_check(s, points))
    return checks


def _g_perp_check(s: System, budget: float, points: int) -> tuple[str, CheckStatus, str]:
    """``G_perp G = 0`` and ``rank G_perp(q_d) = n - m``.

    Without free parameters ``G_perp G`` is evaluated at seeded points near q_d
    (30 digits; max |G_perp G| / (|G_perp| |G|) <= 1e-20 passes), so the result
    is the same on every machine; ``simplify`` under a time budget decides it
    only when free parameters remain.
    """
    assert s.G_perp is not None
    n, m = s.n, s.m
    origin = "given" if s.G_perp_given else "computed"
    bad = _undefined_at_qd(s, _entries("G_perp", s.G_perp))
    if bad is not None:
        return "G_perp", CheckStatus.FAIL, bad if s.G_perp_given else f"computed {bad}"
    pv = s.param_values
    prod = (s.G_perp * s.G).xreplace(pv)
    entries = [(i, j) for i in range(prod.shape[0]) for j in range(prod.shape[1])]
    how = ""
    zero: bool | None
    worst: tuple[int, int] | None = None
    if _sym_zero(prod):
        zero = True
    else:
        scale = _norm(s.G_perp.xreplace(pv)) * _norm(s.G.xreplace(pv))
        if _free_params(s, [*prod, scale]):
            decided = [_is_zero_symbolic(e, budget) for e in prod]
            zero = True if all(d is True for d in decided) else None
        else:
            res = _sampled_residual(s, list(prod), scale, points=points, seed=20240602)
            if res.used == 0:
                zero = None
            elif res.worst <= 1e-20:
                zero = True
                how = f" numerically (max relative residual {res.worst:.1e} at {res.used} seeded points near q_d)"
            else:
                zero = False
                k = max(range(len(res.values)), key=lambda t: abs(res.values[t]))
                worst = entries[k]
                at = ", ".join(f"{x:.3g}" for x in res.where)
                how = f" (relative residual {res.worst:.3g} at q = ({at}))"
    if zero is False:
        assert worst is not None
        e = prod[worst]
        shown = fmt_num(e) if not (e.free_symbols & set(s.q)) else _short_expr(e) + how
        return "G_perp", CheckStatus.FAIL, f"G_perp G is not zero: entry [{worst[0] + 1},{worst[1] + 1}] = {shown}"
    rank_p = sp.Matrix(s.ground(s.G_perp)).rank(simplify=True)
    if rank_p != n - m:
        return "G_perp", CheckStatus.FAIL, f"G_perp ({origin}) has rank {rank_p} at q_d, expected {n - m}"
    if zero is None:
        why = "depends on free parameters and" if _free_params(s, prod) else "could not be evaluated near q_d, so it"
        return "G_perp", CheckStatus.UNDECIDED, f"G_perp ({origin}) G {why} was not shown to be 0"
    return (
        "G_perp",
        CheckStatus.PASS,
        f"G_perp ({origin}) = {_short(s.G_perp.tolist())} annihilates G{how}, rank {n - m}",
    )


def _sample_points(s: System, count: int, *, seed: int, momenta: bool) -> list[list[float]]:
    """Seeded points near q_d (and random momenta) for numeric residual checks."""
    qd = _qd_floats(s)
    rng = random.Random(seed)
    pts = []
    for i in range(count):
        q = [x + (rng.uniform(-0.3, 0.3) if i else 0.0) for x in qd]
        p = [rng.uniform(-1.0, 1.0) for _ in qd] if momenta else []
        pts.append(q + p)
    return pts


def _pde5_check(s: System, gradV: sp.Matrix, points: int) -> Check:
    """Residual of the full potential PDE (5) for ``V_d = Vdn`` (the classical route).

    ``gradV`` is grad V with the parameter values substituted.
    """
    assert s.G_perp is not None and s.Vdn is not None
    pv = s.param_values
    grad_vdn = sp.Matrix([sp.diff(s.Vdn, x) for x in s.q])
    bad = _undefined_at_qd(s, [("Vdn", s.Vdn), *((f"dVdn/d{x}", d) for x, d in zip(s.q, grad_vdn, strict=True))])
    if bad is not None:
        return Check("pde_full", CheckStatus.FAIL, bad)
    try:
        M_inv = inverse(s.M.xreplace(pv))
        Md = s.Md.xreplace(pv) if s.Md is not None else inverse(s.Md_inv.xreplace(pv))  # type: ignore[union-attr]
    except (ValueError, ZeroDivisionError):
        return Check("pde_full", CheckStatus.UNDECIDED, "Vdn: M or M_d is singular, the residual of (5) is not checked")
    residual = list(s.G_perp.xreplace(pv) * (gradV - Md * M_inv * grad_vdn.xreplace(pv)))
    scale = _norm(gradV) + 1
    if _free_params(s, [*residual, scale]):
        return Check("pde_full", CheckStatus.UNDECIDED, "Vdn: the residual of (5) depends on free parameters and is not checked")
    res = _sampled_residual(s, residual, scale, points=points, seed=5)
    if res.used == 0:
        return Check("pde_full", CheckStatus.UNDECIDED, "Vdn: the residual of (5) could not be evaluated near q_d")
    if res.worst <= 1e-20:
        return Check("pde_full", CheckStatus.PASS, f"Vdn solves the full PDE (5) (max relative residual {res.worst:.1e} at {res.used} points)")
    return Check("pde_full", CheckStatus.FAIL, f"Vdn does not solve the full PDE (5): relative residual {res.worst:.3g}")


def _mp_finite_real(values: Iterable[object]) -> bool:
    import mpmath

    return all(mpmath.isfinite(x) and mpmath.im(x) == 0 for x in values)


def kinetic_check(system: System, points: int = 8) -> Check:
    """The kinetic-energy PDE (4), checked at seeded points (q near q_d, random p).

    ``G_perp {grad_q(p^T M^-1 p) - M_d M^-1 grad_q(p^T M_d^-1 p) + 2 J2 M_d^-1 p} = 0``,
    evaluated at 30 digits without a symbolic inverse:
    ``d/dq_j (p^T M^-1 p) = -(M^-1 p)^T (dM/dq_j) (M^-1 p)``.
    With J2 given its failure is a failed check; without J2 the check says
    whether ``J2 = 0`` satisfies (4) (status ``warn`` when it does not, since
    the file then makes no claim about (4)).  Points where a matrix is
    singular or not defined are skipped.
    """
    import mpmath

    s = with_annihilator(system)
    assert s.G_perp is not None
    n = s.n
    pv = s.param_values
    bad = _undefined_at_qd(s, _entries("J2", s.J2)) if s.J2 is not None else None
    if bad is not None:
        return Check("kinetic_pde", CheckStatus.FAIL, bad)
    Mdx = s.Md_inv if s.Md_inv is not None else s.Md
    assert Mdx is not None
    Mdx = Mdx.xreplace(pv)
    M = s.M.xreplace(pv)
    J2 = s.J2.xreplace(pv) if s.J2 is not None else sp.zeros(n, n)
    Gp = s.G_perp.xreplace(pv)
    if _free_params(s, [*Mdx, *M, *J2, *Gp]):
        return Check("kinetic_pde", CheckStatus.SKIP, "(4) is not checked: M, M_d or J2 depend on free parameters")
    qset = set(s.q)
    constant = all(not (e.free_symbols & qset) for e in [*Mdx, *M])
    with_j2 = "with the given J2" if s.J2 is not None else "with J2 = 0"
    if s.J2 is None and constant:
        return Check("kinetic_pde", CheckStatus.PASS, "M and M_d are constant: (4) holds with J2 = 0")
    qs = list(s.q)
    pieces = [M, *[M.diff(x) for x in qs], Mdx, *[Mdx.diff(x) for x in qs], Gp]
    try:
        f_q = sp.lambdify(qs, pieces, modules="mpmath")
        f_j2 = sp.lambdify([*qs, *s.p], J2, modules="mpmath")
    except Exception:  # noqa: BLE001 - lambdify cannot translate it: nothing evaluated
        return Check("kinetic_pde", CheckStatus.UNDECIDED, "(4) could not be evaluated near q_d")
    worst, used = 0.0, 0
    for pt in _sample_points(s, points, seed=4, momenta=True):
        with mpmath.workdps(30):
            try:
                qv = [mpmath.mpf(x) for x in pt[:n]]
                pm = [mpmath.mpf(x) for x in pt[n:]]
                vals = [mpmath.matrix(v) for v in f_q(*qv)]
                J2v = mpmath.matrix(f_j2(*qv, *pm))
                if not _mp_finite_real([x for v in [*vals, J2v] for x in v]):
                    continue
                p = mpmath.matrix(pm)
                Mv, dM, X, dX, Gpv = vals[0], vals[1 : n + 1], vals[n + 1], vals[n + 2 : 2 * n + 2], vals[2 * n + 2]
                if s.Md_inv is not None:
                    Mdinv, dMdinv = X, dX
                else:
                    Mdinv = mpmath.inverse(X)
                    dMdinv = [-Mdinv * d * Mdinv for d in dX]
                v = mpmath.lu_solve(Mv, p)
                g1 = mpmath.matrix([-(v.T * d * v)[0] for d in dM])
                g2 = mpmath.matrix([(p.T * d * p)[0] for d in dMdinv])
                t1 = Gpv * g1
                t2 = Gpv * (mpmath.inverse(Mdinv) * mpmath.lu_solve(Mv, g2))
                t3 = Gpv * (2 * (J2v * (Mdinv * p)))
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                continue
            res = t1 - t2 + t3
            if not _mp_finite_real(res):
                continue
            scale = max(abs(x) for t in (t1, t2, t3) for x in t)
            used += 1
            if scale != 0:
                worst = max(worst, float(max(abs(x) for x in res) / scale))
    if used == 0:
        return Check("kinetic_pde", CheckStatus.UNDECIDED, "(4) could not be evaluated near q_d")
    if worst <= 1e-20:
        return Check("kinetic_pde", CheckStatus.PASS, f"(4) holds {with_j2} (max relative residual {worst:.1e} at {used} points near q_d)")
    status = CheckStatus.FAIL if s.J2 is not None else CheckStatus.WARN
    extra = "" if s.J2 is not None else "; give a J2 that solves (4), or the closed loop is not (10) away from p = 0 (the linearization is unaffected)"
    return Check("kinetic_pde", status, f"(4) does not hold {with_j2}: relative residual {worst:.3g}{extra}")


def _short(rows: list[list[sp.Expr]], limit: int = 60) -> str:
    text = "[" + ", ".join("[" + ", ".join(str(e) for e in r) + "]" for r in rows) + "]"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _short_expr(e: sp.Expr, limit: int = 60) -> str:
    text = str(e)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _pde_check(
    s: System,
    label: str,
    residual: list[sp.Expr],
    left: sp.Matrix,
    grad: sp.Matrix,
    budget: float,
    points: int,
) -> Check:
    """PDE (6) residual check: 30-digit values at seeded points near q_d, or
    ``simplify`` within a budget when free parameters remain in the residual."""
    pv = s.param_values
    grounded = [r.xreplace(pv) for r in residual]
    if all(sp.expand(r) == 0 for r in grounded):
        return Check("pde", CheckStatus.PASS, f"{label} solves (6) identically (symbolic)")
    # Numeric: scale-free residual |G_perp Md M^-1 grad z| / (|left| |grad z|) near q_d.
    scale = _norm(left.xreplace(pv)) * _norm(grad.xreplace(pv))
    if _free_params(s, [*grounded, scale]):
        sym = [_is_zero_symbolic(r, budget) for r in grounded]
        if all(v is True for v in sym):
            return Check("pde", CheckStatus.PASS, f"{label} solves (6) identically (symbolic)")
        return Check("pde", CheckStatus.UNDECIDED, f"{label}: residual of (6) not simplified to 0 with free parameters")
    res = _sampled_residual(s, grounded, scale, points=points, seed=20240601)
    if res.used == 0:
        return Check("pde", CheckStatus.UNDECIDED, f"{label}: the residual of (6) could not be evaluated near q_d")
    if res.worst <= 1e-20:
        how = f"numerically (max relative residual {res.worst:.1e} at {res.used} seeded points within 0.3 of q_d, 30 digits)"
        return Check("pde", CheckStatus.PASS, f"{label} solves (6) {how}")
    at = ", ".join(f"{x:.3g}" for x in res.where)
    return Check(
        "pde",
        CheckStatus.FAIL,
        f"{label} does not solve (6): relative residual |G_perp M_d M^-1 grad z| = {res.worst:.3g} at q = ({at})",
    )
