"""A :class:`~idapbc_cli.model.system.System` from sympy objects, without a system file.

This module owns the conversion behind :meth:`System.from_sympy <idapbc_cli.model.system.System.from_sympy>`:
a user of ``sympy.physics.mechanics`` passes the mass matrix and potential of a
``LagrangesMethod`` or ``KanesMethod`` model (coordinates may be dynamic
symbols ``q(t)``), the input matrix, the desired inertia and the invariants.
Nothing is parsed: the inputs are sympy objects already.  They are validated
instead: every entry must be a sympy expression (or a Python number) in the
coordinates and the declared parameters only, without undefined functions or
derivatives.  A problem is an :class:`~idapbc_cli.base.errors.IdapbcError` with the
name of the argument.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import sympy as sp
from sympy.core.function import AppliedUndef

from ..base.errors import IdapbcError, Position
from ..base.fmt import fmt_short
from .expr import ALLOWED_FUNCTIONS, MAX_EXPONENT, MAX_NUMBER_BITS, MAX_TREE_NODES, tree_size
from .parts import MAX_GAIN, Invariant, kv_beyond_range
from .spec import Scalar, SystemSpec, name_problem

__all__ = ["FromSympyError", "admissible", "system_fields"]


class FromSympyError(IdapbcError):
    """An argument of ``System.from_sympy`` is not what the method needs."""


def _pos(name: str) -> Position:
    return Position(name, 1, 1)


def _scalar(e: sp.Expr | None, where: str) -> Scalar:
    """Display text of a value (never parsed back)."""
    p = _pos(where)
    return Scalar(None if e is None else str(e), p, p, is_number=bool(e is not None and e.is_Rational))


def _as_expr(x: Any, what: str) -> sp.Expr:
    if isinstance(x, bool):
        raise FromSympyError(f"{what}: expected a sympy expression or a number, got {x!r}")
    if isinstance(x, int):
        return sp.Integer(x)
    if isinstance(x, float):
        if not math.isfinite(x):
            raise FromSympyError(f"{what}: expected a finite number, got {x!r}")
        return sp.Float(x)
    if isinstance(x, sp.Expr):
        return x
    raise FromSympyError(f"{what}: expected a sympy expression or a number, got {type(x).__name__}")


def _as_matrix(x: Any, what: str) -> sp.Matrix:
    if isinstance(x, sp.MatrixBase):
        rows = x.tolist()
    elif isinstance(x, Sequence) and not isinstance(x, str):
        rows = [list(r) if isinstance(r, Sequence) and not isinstance(r, str) else [r] for r in x]
    else:
        raise FromSympyError(f"{what}: expected a matrix (sympy Matrix or nested lists), got {type(x).__name__}")
    if not rows or len({len(r) for r in rows}) != 1:
        raise FromSympyError(f"{what}: expected a non-empty matrix with rows of one length")
    return sp.Matrix([[_as_expr(e, f"{what}[{i + 1},{j + 1}]") for j, e in enumerate(r)] for i, r in enumerate(rows)])


def _name(value: object, what: str) -> str:
    """``value`` when it passes the name rule of system files (:func:`idapbc_cli.model.spec.name_problem`).

    Names reach generated code (``idapbc controller``): a name the YAML reader
    refuses is refused here too.
    """
    problem = name_problem(value)
    if problem is not None:
        raise FromSympyError(f"{what}: {problem}")
    return str(value)


def _coordinate(c: Any, k: int) -> tuple[sp.Basic, sp.Symbol]:
    """(what the user wrote, the real Symbol that replaces it)."""
    if isinstance(c, sp.Symbol):
        return c, sp.Symbol(_name(c.name, f"q[{k + 1}]"), real=True)
    if isinstance(c, AppliedUndef):  # a dynamic symbol q(t) of sympy.physics.mechanics
        return c, sp.Symbol(_name(c.func.__name__, f"q[{k + 1}]"), real=True)
    raise FromSympyError(f"q[{k + 1}]: expected a sympy Symbol or a dynamic symbol q(t), got {c!r}")


def system_fields(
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
) -> dict[str, Any]:
    """The fields of a :class:`~idapbc_cli.model.system.System` from sympy objects.

    :meth:`System.from_sympy <idapbc_cli.model.system.System.from_sympy>` builds
    the System from them (this module sits below it and does not build one).

    Parameters
    ----------
    q, M, V, G, Md, Md_inv, invariants, qd, Kv, J2, G_perp, Vdn, params, p, gains, name
        As in :meth:`System.from_sympy <idapbc_cli.model.system.System.from_sympy>`,
        which documents each (its signature is this function's, a test pins it).

    Returns
    -------
    dict
        Keyword arguments of ``System`` (``G_perp`` may still be None).

    Raises
    ------
    FromSympyError
        An argument is not a sympy expression or matrix, uses a symbol that is not
        a coordinate or a parameter, or contains an undefined function.
    """
    if (Md is None) == (Md_inv is None):
        raise FromSympyError("give exactly one of Md and Md_inv")
    if not isinstance(name, str):
        raise FromSympyError(f"name: expected text, got {type(name).__name__}")
    lists: tuple[tuple[str, object, Any], ...] = (
        ("q", q, Iterable | sp.MatrixBase), ("invariants", invariants, Iterable), ("p", p, Sequence | sp.MatrixBase),
    )
    for what, value, kinds in lists:
        if value is not None and (isinstance(value, str) or not isinstance(value, kinds)):
            raise FromSympyError(f"{what}: expected a list, got {type(value).__name__}")
    mappings: tuple[tuple[str, object], ...] = (("qd", qd), ("params", params), ("gains", gains))
    for what, mapping in mappings:
        if mapping is not None and not isinstance(mapping, Mapping):
            raise FromSympyError(f"{what}: expected a mapping (a dict), got {type(mapping).__name__}")
    pairs = [_coordinate(c, k) for k, c in enumerate(q)]
    if not pairs:
        raise FromSympyError("q: expected at least one coordinate")
    names = [s.name for _, s in pairs]
    if len(set(names)) != len(names):
        raise FromSympyError(f"q: coordinates must have distinct names, got {', '.join(names)}")
    subs: dict[sp.Basic, sp.Basic] = {user: mine for user, mine in pairs}
    qs = tuple(mine for _, mine in pairs)
    n = len(qs)
    mom = tuple(sp.Symbol(f"p{i + 1}", real=True) for i in range(n))
    if p is not None:
        if len(p) != n:
            raise FromSympyError(f"p: expected {n} momenta, got {len(p)}")
        subs.update(dict(zip(p, mom, strict=True)))
    param_syms: dict[sp.Symbol, sp.Symbol] = {}
    values: dict[sp.Symbol, sp.Expr] = {}
    taken = {nm: "a coordinate" for nm in names} | {s.name: "a momentum" for s in mom}
    for sym in (params or {}):
        if not isinstance(sym, sp.Symbol):
            raise FromSympyError(f"params: keys must be sympy Symbols, got {sym!r}")
        if sym.name in taken:
            # Its value would replace the coordinate (or momentum) everywhere: the model
            # checked and the law exported would freeze it.
            raise FromSympyError(
                f"params[{sym.name}]: {sym.name} is {taken[sym.name]}; a parameter needs another name"
            )
        taken[sym.name] = "a parameter"
        mine = sp.Symbol(_name(sym.name, f"params[{sym.name!r}]"), real=True)
        param_syms[sym] = mine
        subs[sym] = mine
    for sym, val in (params or {}).items():
        mine = param_syms[sym]
        values[mine] = mine if val is None else _clean(_as_expr(val, f"params[{sym}]"), subs, f"params[{sym}]", set())
    allowed = set(qs) | set(param_syms.values())

    def expr(x: Any, what: str, momenta: bool = False) -> sp.Expr:
        return _clean(_as_expr(x, what), subs, what, allowed | (set(mom) if momenta else set()))

    def matrix(x: Any, what: str, *, coords: bool = True, momenta: bool = False) -> sp.Matrix | None:
        if x is None:
            return None
        Mx = _as_matrix(x, what)
        ok = (allowed if coords else set(param_syms.values())) | (set(mom) if momenta else set())
        return Mx.applyfunc(lambda e: _clean(e, subs, what, ok))

    Mm = matrix(M, "M")
    Gm = matrix(G, "G")
    assert Mm is not None and Gm is not None
    Vx = expr(V, "V")
    invs: list[Invariant] = []
    for i, item in enumerate(invariants):
        if not (isinstance(item, tuple | list) and len(item) == 2 and isinstance(item[1], str)):
            raise FromSympyError(f"invariants[{i + 1}]: expected a pair (expression, gain name)")
        _name(item[1], f"invariants[{i + 1}] gain")
        z = expr(item[0], f"invariants[{i + 1}]")
        invs.append(Invariant(z, item[1], str(z), _pos(f"invariants[{i + 1}]")))
    if not invs:
        raise FromSympyError("invariants: expected at least one (expression, gain name) pair")
    qd_vals = dict.fromkeys(qs, sp.S.Zero)
    for c, v in (qd or {}).items():
        key = subs.get(c, c) if isinstance(c, sp.Basic) else next((s for s in qs if s.name == c), None)
        if key not in qd_vals:
            raise FromSympyError(f"qd: {c!r} is not a coordinate (coordinates: {', '.join(names)})")
        qd_vals[key] = _clean(_as_expr(v, f"qd[{c}]"), subs, f"qd[{c}]", set(param_syms.values()))
    gain_vals = None
    if gains is not None:
        gain_vals = {_name(str(g) if isinstance(g, sp.Symbol) else g, f"gains[{g!r}]"): _clean(_as_expr(v, f"gains[{g}]"), subs, f"gains[{g}]", set(param_syms.values())) for g, v in gains.items()}
    Mdm, Mdi = matrix(Md, "Md"), matrix(Md_inv, "Md_inv")
    Kvm = matrix(Kv, "Kv", coords=False)
    for i, j, v in kv_beyond_range(Kvm, values) if Kvm is not None else ():
        raise FromSympyError(f"Kv[{i + 1},{j + 1}]: {fmt_short(v)} is out of range (the limit is {MAX_GAIN:.0e}, as for the gains)")
    Gp = matrix(G_perp, "G_perp")
    spec = SystemSpec(
        path=f"<{name}>",
        name=name,
        description="",
        source="built with System.from_sympy",
        coordinates=tuple((c, _pos(f"q[{k + 1}]")) for k, c in enumerate(names)),
        parameters=tuple(
            (s.name, _scalar(None if values[s] == s else values[s], f"params[{s}]"), _pos(f"params[{s}]"))
            for s in param_syms.values()
        ),
        M=(), V=_scalar(Vx, "V"), G=(), G_perp=None, Md=None, Md_inv=None,
        invariants=(), equilibrium=(), gains=None, Kv=None, J2=None, Vdn=None,
    )
    return dict(
        spec=spec,
        q=qs,
        p=mom,
        params=tuple(param_syms.values()),
        param_values=values,
        free=tuple(s for s, v in values.items() if v == s),
        M=Mm,
        V=Vx,
        G=Gm,
        G_perp=Gp,
        G_perp_given=Gp is not None,
        Md=Mdm,
        Md_inv=Mdi,
        invariants=tuple(invs),
        qd=tuple(qd_vals[s] for s in qs),
        gains=gain_vals,
        Kv=Kvm,
        J2=matrix(J2, "J2", momenta=True),
        Vdn=None if Vdn is None else expr(Vdn, "Vdn"),
    )


def _clean(e: sp.Expr, subs: Mapping[sp.Basic, sp.Basic], what: str, allowed: set[sp.Symbol]) -> sp.Expr:
    """``e`` in our symbols; refuse undefined functions, derivatives and unknown symbols."""
    out = e.xreplace(dict(subs))
    admissible(out, what)
    if out.has(sp.Derivative):
        raise FromSympyError(f"{what}: contains a derivative ({out}); pass expressions in q only")
    undef = out.atoms(AppliedUndef)
    if undef:
        raise FromSympyError(
            f"{what}: contains the undefined function(s) {', '.join(sorted(map(str, undef)))};"
            " pass the coordinates as q (dynamic symbols are accepted there)"
        )
    extra = sorted(str(s) for s in out.free_symbols - allowed)
    if extra:
        raise FromSympyError(
            f"{what}: unknown symbol(s) {', '.join(extra)} (coordinates and params only)"
        )
    return out


#: The sympy classes of the functions of the expression language (``sqrt`` is a Pow).
_FUNCTION_CLASSES: frozenset[type] = frozenset(
    getattr(sp, "Abs" if f == "abs" else f) for f in ALLOWED_FUNCTIONS if f != "sqrt"
)
_HUGE = sp.Integer(2) ** MAX_NUMBER_BITS


def admissible(e: sp.Basic, what: str) -> None:
    """Refuse what a system file could not say: the one validator of sympy input.

    The language of :mod:`idapbc_cli.model.expr`: rational, finite float and symbol atoms,
    ``pi`` and ``E``, ``+ * **`` and :data:`~idapbc_cli.model.expr.ALLOWED_FUNCTIONS`; numbers
    within :data:`~idapbc_cli.model.expr.MAX_NUMBER_BITS` bits, numeric exponents within
    :data:`~idapbc_cli.model.expr.MAX_EXPONENT` and at most :data:`~idapbc_cli.model.expr.MAX_TREE_NODES`
    nodes.  Anything else (``I``, ``nan``, ``oo``, ``floor``, an unevaluated ``Integral``,
    a ``Piecewise``, ``10**5000``) is a :class:`FromSympyError` naming ``what``.
    """
    if tree_size(e, MAX_TREE_NODES) > MAX_TREE_NODES:
        raise FromSympyError(f"{what}: the expression has more than {MAX_TREE_NODES} nodes")
    stack = [e]
    while stack:
        x = stack.pop()
        if isinstance(x, sp.Symbol) or x is sp.pi or x is sp.E:
            continue
        if x is sp.I:
            raise FromSympyError(f"{what}: complex numbers are not allowed (contains I)")
        if isinstance(x, sp.Rational):
            if max(int(x.p).bit_length(), int(x.q).bit_length()) > MAX_NUMBER_BITS:
                raise FromSympyError(f"{what}: a number has more than {MAX_NUMBER_BITS} bits")
            continue
        if isinstance(x, sp.Float) and x.is_finite:
            if x != 0 and not (1 / _HUGE <= abs(x) <= _HUGE):
                raise FromSympyError(f"{what}: a float is out of range (beyond 2**+-{MAX_NUMBER_BITS})")
            continue
        if x.is_Number or x.is_NumberSymbol:
            raise FromSympyError(f"{what}: {x} is not allowed (a finite real number, pi or E)")
        if isinstance(x, sp.Pow):
            ex = x.args[1]
            if ex.is_Number and abs(ex) > MAX_EXPONENT:
                raise FromSympyError(f"{what}: the exponent {ex} is larger than {MAX_EXPONENT} in absolute value")
            stack.extend(x.args)
            continue
        if isinstance(x, sp.Add | sp.Mul) or type(x) in _FUNCTION_CLASSES:
            stack.extend(x.args)
            continue
        if isinstance(x, AppliedUndef | sp.Derivative):
            continue  # named by the checks of _clean
        raise FromSympyError(
            f"{what}: {type(x).__name__} is not allowed (a system file's language: numbers, pi, E,"
            f" + - * / ** and {', '.join(sorted(ALLOWED_FUNCTIONS))})"
        )
