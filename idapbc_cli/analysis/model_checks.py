"""Model checks: is a system file a usable design?

This module owns the checks of ``idapbc validate`` (and the first stage of
``check``) and their results: dimensions, symmetry, positive definiteness of
M, M_d and Kv, the ranks of G and G_perp, the equilibrium (G_perp grad V = 0
at q_d), the homogeneous PDE (6) for each invariant and its gradient, the
full PDE (5) with a particular solution, and the kinetic PDE (4).  Checks
never raise: an entry that is not defined (or not real) at ``q_d`` is a failed
check naming it.  Residuals are decided by 30-digit values at seeded points
near ``q_d`` unless free parameters remain in them (then ``simplify`` under a
bound on the expression's size, decided before the call); see docs/method.md,
"Model checks" and "Size bounds and the deadline".
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum

import sympy as sp

from ..base.deadline import step
from ..base.exact import (
    MAX_SIMPLIFY_NODES,
    defect,
    eigenvalues_at,
    expandable,
    is_exact,
    positive_definite,
    sign_of,
    tree_size,
)
from ..base.fmt import fmt_num
from ..base.reprs import short_repr
from ..model.expr import numeric_function
from ..model.system import (
    System,
    inverse,
    matrix_entries,
    real_value,
    undefined_at_qd,
    with_annihilator,
)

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

    def __repr__(self) -> str:
        """``Check(id='M_pd', status=pass, detail='...')``, at most 200 characters."""
        return short_repr("Check", [("id", self.id), ("status", self.status), ("detail", self.detail)])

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



# ---------------------------------------------------------------------------
# Model checks
# ---------------------------------------------------------------------------


def _expand_zero(e: sp.Expr) -> bool | None:
    """Whether ``expand(e)`` is 0 (True), is not (False), or is too large to expand (None).

    "Too large" is decided by size before the call (:func:`idapbc_cli.base.exact.expandable`),
    so the answer is the same on every machine.
    """
    if e == 0:
        return True
    if not expandable(e):
        return None
    try:
        return bool(sp.expand(e) == 0)
    except Exception:  # noqa: BLE001 - sympy internals; treat as undecided
        return None


def _is_zero_symbolic(e: sp.Expr) -> bool | None:
    """True if ``e`` expands or simplifies to 0, None if undecided.

    ``simplify`` runs only on expressions of at most
    :data:`idapbc_cli.base.exact.MAX_SIMPLIFY_NODES` nodes (decided before the call).
    """
    if _expand_zero(e):
        return True
    if tree_size(e, MAX_SIMPLIFY_NODES) > MAX_SIMPLIFY_NODES:
        return None
    try:
        return bool(sp.simplify(e) == 0) or None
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
    fn = numeric_function(list(syms), list(exprs), modules="mpmath")

    def call(point: Sequence[float]) -> list[complex]:
        import mpmath

        with mpmath.workdps(30):
            vals = fn(*[mpmath.mpf(x) for x in point])
            return [complex(v) for v in vals]

    return call


def _qd_floats(s: System) -> list[float]:
    return [real_value(v) for v in s.ground(sp.Matrix(s.qd), at_qd=False)]


def points_near_qd(s: System, seed: int) -> Iterator[list[float]]:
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


#: Residuals below this, evaluated at 30 digits, are float noise and print as "< 1e-25".
NOISE_FLOOR = 1e-25


def _residual_text(worst: float) -> str:
    """``2.7e-31`` is noise of the 30-digit evaluation: shown as ``< 1e-25`` (docs/method.md, "Model checks")."""
    return "< 1e-25" if worst < NOISE_FLOOR else f"{worst:.1e}"


def sampled_residual(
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
    for tries, pt in enumerate(points_near_qd(s, seed)):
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
    """Every entry expands to 0 (False when one is too large to expand)."""
    return all(_expand_zero(e) is True for e in Mx)


def _norm(Mx: sp.Matrix) -> sp.Expr:
    return sp.sqrt(sum(e**2 for e in Mx))


def run_checks(system: System, *, points: int = 12) -> list[Check]:
    """Run the model checks of ``idapbc validate`` on a built system.

    Parameters
    ----------
    system
        The system (``G_perp`` is computed when absent).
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
    step("model checks")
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
    open_: list[str] = []
    for label, Mx in (("M", s.M), (md_name, Md_any)):
        for i in range(n):
            for j in range(i + 1, n):
                same = _expand_zero(Mx[i, j] - Mx[j, i])
                if same is False:
                    asym.append(f"{label}[{i + 1},{j + 1}] = {_short_expr(Mx[i, j])} but {label}[{j + 1},{i + 1}] = {_short_expr(Mx[j, i])}")
                elif same is None:
                    open_.append(f"{label}[{i + 1},{j + 1}] = {label}[{j + 1},{i + 1}]")
    if s.J2 is not None:
        skew = [_expand_zero(e) for e in s.J2 + s.J2.T]
        if any(v is False for v in skew):
            asym.append("J2 is not skew-symmetric")
        elif any(v is None for v in skew):
            open_.append("J2 + J2^T = 0")
    if not asym and open_:
        add("symmetry", CheckStatus.UNDECIDED, f"{open_[0]} was not decided: it is too large to expand (beyond the size bounds of docs/method.md)")
    elif asym:
        add("symmetry", CheckStatus.FAIL, asym[0] + (f" (and {len(asym) - 1} more)" if len(asym) > 1 else ""))
    else:
        add("symmetry", CheckStatus.PASS, f"M and {md_name} are symmetric")

    # -- positive definiteness at q_d ----------------------------------------
    def pd_check(cid: str, label: str, name: str, raw: sp.Matrix) -> None:
        bad = undefined_at_qd(s, matrix_entries(name, raw))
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
    bad = undefined_at_qd(s, matrix_entries("G", s.G))
    if bad is not None:
        add("G_rank", CheckStatus.FAIL, bad)
    else:
        rank_G = sp.Matrix(s.ground(s.G)).rank(simplify=True)
        if rank_G == m:
            add("G_rank", CheckStatus.PASS, f"G has rank {m} at q_d")
        else:
            add("G_rank", CheckStatus.FAIL, f"G has rank {rank_G} at q_d, expected {m}")
    add(*_g_perp_check(s, points))

    # -- equilibrium -----------------------------------------------------------
    gradV = sp.Matrix([sp.diff(s.V, x) for x in s.q])
    bad = undefined_at_qd(s, [("V", s.V), *((f"dV/d{x}", d) for x, d in zip(s.q, gradV, strict=True))])
    at = list(s.ground(s.G_perp * gradV))
    if bad is None and any(defect(v) for v in at):
        bad = "G_perp grad V is not defined at q_d (G_perp is not)"
    rough = None if bad is not None else _nonsmooth_at_qd(s, [("V", s.V), *((f"dV/d{x}", d) for x, d in zip(s.q, gradV, strict=True))])
    if bad is not None:
        add("equilibrium", CheckStatus.FAIL, bad)
    elif rough is not None and rough[0] is not CheckStatus.PASS:
        add("equilibrium", rough[0], f"V is not twice differentiable at q_d, so the linearization is undefined: {rough[1]}")
    else:
        signs = [_sign_own_scale(s, i, gradV) for i in range(len(at))]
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
        checks.append(_pde_check(s, label, residual, left, grad, points))
        bad = undefined_at_qd(s, [("z", inv.expr), *((f"dz/d{x}", d) for x, d in zip(s.q, grad, strict=True))])
        if bad is not None:
            add("invariant_gradient", CheckStatus.FAIL, f"{label}: {bad}")
            continue
        rough = _nonsmooth_at_qd(s, [("z", inv.expr), *((f"dz/d{x}", d) for x, d in zip(s.q, grad, strict=True))])
        if rough is not None:
            add("invariant_gradient", rough[0], f"{label}: z is not twice differentiable at q_d, so alpha is undefined: {rough[1]}")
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
    if s.correction_spec is not None:
        checks.append(correction_check(s, failed=any(c.status is CheckStatus.FAIL for c in checks)))
    return checks


def correction_check(s: System, *, failed: bool = False) -> Check:
    """The ``correction`` check: does the file's C make J_C symmetric at q_d?

    Only for files with a ``correction:`` key (docs/method.md, "The exactness
    correction").  An explicit C passes when ``J_C = M M_d^-1 (D + G C)`` is
    symmetric and fails with the residual otherwise; ``min-norm`` passes with
    the C it finds, and warns when no C exists for this M_d.
    """
    from ..base.errors import IdapbcError
    from .condition import condition_matrices
    from .correction import correct, correction_for

    if failed:
        return Check("correction", CheckStatus.SKIP, "not judged: another model check failed")
    if s.free:
        return Check("correction", CheckStatus.SKIP, "not judged: free parameters remain")
    try:
        cm = condition_matrices(s)
        if s.correction_spec == "min-norm":
            corr = correct(cm, with_target=False)
            if not corr.exists:
                return Check("correction", CheckStatus.WARN, f"min-norm: {corr.reason}")
            rows = corr.C_text() or [[f"{x:.6g}" for x in row] for row in corr.C_float().tolist()]
            shown = "[" + ", ".join("[" + ", ".join(r) + "]" for r in rows) + "]"
            return Check("correction", CheckStatus.PASS, f"min-norm: C = {shown} makes J_C symmetric at q_d")
        correction_for(s, cm)
    except IdapbcError as exc:
        return Check("correction", CheckStatus.FAIL, "; ".join(p.message.removeprefix("correction: ") for p in exc.problems))
    return Check("correction", CheckStatus.PASS, "the given C makes J_C = M M_d^-1 (D + G C) symmetric at q_d")


#: Functions that are not differentiable where their argument vanishes.
_KINKS = (sp.Abs, sp.sign, sp.Heaviside, sp.DiracDelta, sp.Min, sp.Max, sp.floor, sp.ceiling, sp.re, sp.im, sp.arg)


def _nonsmooth_at_qd(s: System, items: Sequence[tuple[str, sp.Expr]]) -> tuple[CheckStatus, str] | None:
    """The first term of ``items`` that is not smooth at q_d, as ``(FAIL, text)``.

    A term is ``abs``, ``sign`` (and the like) of an argument that vanishes at q_d,
    a non-integer power of a base that vanishes there (``sqrt(q1**2)`` is
    ``Abs(q1)``), or a ``Piecewise``.  sympy gives ``sign(0) = 0``, so without this
    a kink at q_d looks like a smooth minimum.  ``(UNDECIDED, text)`` when free
    parameters keep it open; None when every term is smooth at q_d.
    """
    pv = s.param_values
    subs = {q: v.xreplace(pv) for q, v in zip(s.q, s.qd, strict=True)}
    qset = set(s.q)
    undecided: str | None = None
    for label, raw in items:
        stack = [raw.xreplace(pv)]
        while stack:
            e = stack.pop()
            if not (e.free_symbols & qset):
                continue
            stack.extend(e.args)
            if isinstance(e, sp.Piecewise):
                return CheckStatus.FAIL, f"{label} has the piecewise term {_short_expr(e)}"
            if isinstance(e, _KINKS):
                arg = e.args[0]
            elif e.is_Pow and not e.exp.is_integer:
                arg = e.base
            else:
                continue
            if not (arg.free_symbols & qset):
                continue
            at = arg.xreplace(subs)
            try:
                zero = sign_of(at) == 0 if not defect(at) else False
                known = not at.free_symbols
            except ValueError:
                continue
            if zero and known:
                return CheckStatus.FAIL, f"{label} has the term {_short_expr(e)}, and {_short_expr(arg)} = 0 at q_d"
            if not known and undecided is None:
                undecided = f"{label} has the term {_short_expr(e)}, and free parameters leave open whether {_short_expr(arg)} = 0 at q_d"
    return (CheckStatus.UNDECIDED, undecided) if undecided else None


def _sign_own_scale(s: System, row: int, gradV: sp.Matrix) -> int | None:
    """Sign of row ``row`` of G_perp grad V at q_d, on the scale of its own terms.

    Exact when the value is rational; otherwise zero means ``|value| <= REL_TOL``
    times the largest term ``|G_perp[row, j] dV/dq_j|``, so that a large force along an
    actuated direction (which G_perp cancels) does not hide an unmatched one.
    """
    assert s.G_perp is not None
    terms = [s.ground(s.G_perp[row, j] * gradV[j]) for j in range(s.n)]
    value = s.ground(sum((s.G_perp[row, j] * gradV[j] for j in range(s.n)), sp.S.Zero))
    if is_exact(value) or any(t.free_symbols for t in terms):
        return sign_of(value)
    scale = max([abs(real_value(t)) for t in terms] + [1e-300])
    return sign_of(value, scale)


def _g_perp_check(s: System, points: int) -> tuple[str, CheckStatus, str]:
    """``G_perp G = 0`` and ``rank G_perp(q_d) = n - m``.

    Without free parameters ``G_perp G`` is evaluated at seeded points near q_d
    (30 digits; max |G_perp G| / (|G_perp| |G|) <= 1e-20 passes), so the result
    is the same on every machine; ``simplify`` (bounded by size) decides it
    only when free parameters remain.
    """
    assert s.G_perp is not None
    n, m = s.n, s.m
    origin = "given" if s.G_perp_given else "computed"
    bad = undefined_at_qd(s, matrix_entries("G_perp", s.G_perp))
    if bad is not None:
        return "G_perp", CheckStatus.FAIL, bad if s.G_perp_given else f"computed {bad}"
    rough = _nonsmooth_at_qd(s, matrix_entries("G_perp", s.G_perp) + matrix_entries("G", s.G))
    if rough is not None:
        return "G_perp", rough[0], f"G_perp ({origin}) is not differentiable at q_d, so Jg is undefined: {rough[1]}"
    pv = s.param_values
    prod = (s.G_perp * s.G).xreplace(pv)
    entries = [(i, j) for i in range(prod.shape[0]) for j in range(prod.shape[1])]
    how = ""
    used = 0
    zero: bool | None
    worst: tuple[int, int] | None = None
    if _sym_zero(prod):
        zero = True
    else:
        scale = _norm(s.G_perp.xreplace(pv)) * _norm(s.G.xreplace(pv))
        if _free_params(s, [*prod, scale]):
            decided = [_is_zero_symbolic(e) for e in prod]
            zero = True if all(d is True for d in decided) else None
        else:
            res = sampled_residual(s, list(prod), scale, points=points, seed=20240602)
            used = res.used
            if res.used < points:
                zero = None
            elif res.worst <= 1e-20:
                zero = True
                how = f" numerically (max relative residual {_residual_text(res.worst)} at {res.used} seeded points near q_d)"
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
        why = (
            "depends on free parameters and"
            if _free_params(s, prod)
            else f"could be evaluated at only {used} of {points} points near q_d"
            " (elsewhere a value is not finite or not real), so it"
        )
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
    bad = undefined_at_qd(s, [("Vdn", s.Vdn), *((f"dVdn/d{x}", d) for x, d in zip(s.q, grad_vdn, strict=True))])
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
    res = sampled_residual(s, residual, scale, points=points, seed=5)
    if res.used < points:
        return Check("pde_full", CheckStatus.UNDECIDED, f"Vdn: the residual of (5) could be evaluated at only {res.used} of {points} points near q_d (elsewhere a value is not finite or not real)")
    if res.worst <= 1e-20:
        return Check("pde_full", CheckStatus.PASS, f"Vdn solves the full PDE (5) (max relative residual {_residual_text(res.worst)} at {res.used} points)")
    return Check("pde_full", CheckStatus.FAIL, f"Vdn does not solve the full PDE (5): relative residual {res.worst:.3g}")


def _mp_finite_real(values: Iterable[object]) -> bool:
    import mpmath

    return all(mpmath.isfinite(x) and mpmath.im(x) == 0 for x in values)


def kinetic_holds_trivially(system: System) -> bool:
    """(4) holds with J2 = 0 at once: no J2 is given and M and M_d do not depend on q.

    Then ``grad_q(p^T M^-1 p)`` and ``grad_q(p^T M_d^-1 p)`` vanish identically.  The one
    place this is decided (the ``kinetic_pde`` check, and the sweep for every point).
    """
    Mdx = system.Md_inv if system.Md_inv is not None else system.Md
    if system.J2 is not None or Mdx is None:
        return False
    qset = set(system.q)
    return all(not (e.free_symbols & qset) for e in [*Mdx, *system.M])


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
    bad = undefined_at_qd(s, matrix_entries("J2", s.J2)) if s.J2 is not None else None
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
    with_j2 = "with the given J2" if s.J2 is not None else "with J2 = 0"
    if kinetic_holds_trivially(s):
        return Check("kinetic_pde", CheckStatus.PASS, "M and M_d are constant: (4) holds with J2 = 0")
    qs = list(s.q)
    # Entrywise: the same matrices as ``Mx.diff(x)``, which goes through sympy's array
    # derivatives (importing them, and differentiating every entry twice).
    def d(Mx: sp.Matrix, x: sp.Symbol) -> sp.Matrix:
        return Mx.applyfunc(lambda e: e.diff(x))

    pieces = [M, *[d(M, x) for x in qs], Mdx, *[d(Mdx, x) for x in qs], Gp]
    try:
        f_q = numeric_function(qs, pieces, modules="mpmath")
        f_j2 = numeric_function([*qs, *s.p], J2, modules="mpmath")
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
    if used < points:
        return Check("kinetic_pde", CheckStatus.UNDECIDED, f"(4) could be evaluated at only {used} of {points} points near q_d (elsewhere a value is not finite or not real)")
    if worst <= 1e-20:
        return Check("kinetic_pde", CheckStatus.PASS, f"(4) holds {with_j2} (max relative residual {_residual_text(worst)} at {used} points near q_d)")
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
    points: int,
) -> Check:
    """PDE (6) residual check: 30-digit values at seeded points near q_d, or
    ``simplify`` (bounded by size) when free parameters remain in the residual."""
    pv = s.param_values
    grounded = [r.xreplace(pv) for r in residual]
    if all(_expand_zero(r) is True for r in grounded):
        return Check("pde", CheckStatus.PASS, f"{label} solves (6) identically (symbolic)")
    # Numeric: scale-free residual |G_perp Md M^-1 grad z| / (|left| |grad z|) near q_d.
    scale = _norm(left.xreplace(pv)) * _norm(grad.xreplace(pv))
    if _free_params(s, [*grounded, scale]):
        sym = [_is_zero_symbolic(r) for r in grounded]
        if all(v is True for v in sym):
            return Check("pde", CheckStatus.PASS, f"{label} solves (6) identically (symbolic)")
        return Check("pde", CheckStatus.UNDECIDED, f"{label}: residual of (6) not simplified to 0 with free parameters")
    res = sampled_residual(s, grounded, scale, points=points, seed=20240601)
    if res.used < points:
        return Check("pde", CheckStatus.UNDECIDED, f"{label}: the residual of (6) could be evaluated at only {res.used} of {points} points near q_d (elsewhere a value is not finite or not real)")
    if res.worst <= 1e-20:
        how = f"numerically (max relative residual {_residual_text(res.worst)} at {res.used} seeded points within 0.3 of q_d, 30 digits)"
        return Check("pde", CheckStatus.PASS, f"{label} solves (6) {how}")
    at = ", ".join(f"{x:.3g}" for x in res.where)
    return Check(
        "pde",
        CheckStatus.FAIL,
        f"{label} does not solve (6): relative residual |G_perp M_d M^-1 grad z| = {res.worst:.3g} at q = ({at})",
    )
