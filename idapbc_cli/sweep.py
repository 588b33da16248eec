"""``idapbc sweep``: condition (8) over many parameter and gain values.

This module owns batch evaluation of what ``idapbc check`` decides for one
point: the one-time symbolic preparation, the vectorized numeric figures and
the orchestration of a sweep.  The points themselves (grids, point files,
shards) are :mod:`idapbc_cli.points`; the output (columns, writers, summaries,
atomic files) is :mod:`idapbc_cli.writers`; joining shards is
:mod:`idapbc_cli.merge`.

Preparation (once per sweep)
    The swept parameters are set to ``null`` (``build_system(spec, overrides)``),
    so they stay free symbols, also through the parameters that depend on them.
    :func:`~idapbc_cli.condition.condition_matrices` gives alpha, beta, J, M,
    M_d, G, G_perp and Jg at q_d as expressions of the swept symbols, compiled
    once by ``sympy.lambdify(..., cse=True)`` into one numpy function evaluated
    on whole chunks of points.  Gains enter no expression: alpha is per unit gain.
    The list of model checks comes from :func:`~idapbc_cli.checks.run_checks` at
    the first point (numbers, seeded sampling: the same in every shard), not on
    the free-symbol system, whose ``simplify`` runs under a time budget and may
    decide differently from one process to the next.

Per point (numpy, vectorized over a chunk)
    * the model checks that depend on the swept numbers: ``M_pd``, ``Md_pd``,
      ``Kv_pd`` (batched eigenvalues), ``G_rank`` and ``G_perp`` (batched ranks),
      ``equilibrium`` (G_perp grad V at q_d) and ``invariant_gradient``; a check
      with no vectorized form (``pde``, ``kinetic_pde``, ...) runs with sympy at
      the *spot points* (first, middle, last; ``--spot-checks``) and is listed
      in the ``unchecked`` column of the other rows; structural checks
      (dimensions, symmetry) and checks whose inputs do not involve the swept
      names are decided once;
    * one gain, n = 2: the cases of (14), rho, (15) and the exact bound in
      closed form (rank-one alpha); one gain, any n: the null-space / Schur
      formula with batched eigen-decompositions; several gains: Finsler's test
      batched, then per point the cached Parameter LMI of :mod:`idapbc_cli.lmi`
      and the per-gain infima;
    * with ``--linearize``: A_cl batched, ``numpy.linalg.eigvals`` batched, and
      :func:`idapbc_cli.closed_loop.assess` (50 digits) only where the largest
      real part is within ``sqrt(eps) max(1, |A_cl|_F)`` of zero.

Decisions on floats use the tolerance of ``check`` for inexact numbers
(:data:`idapbc_cli.exact.REL_TOL`, relative to the scale of beta).  ``check``
decides exactly when every input is rational; the two agree except within
that tolerance of a boundary.

Verdict and ``reason`` codes (one per row)
    ``model:<id>`` a model check failed (``model:finite`` when a value is not a
    finite real number); ``infeasible`` no gain satisfies (8);
    ``lmi-inconclusive`` no verified LMI answer; ``gains-violate`` the given or
    swept gains violate (8); with ``--linearize``: ``hurwitz`` (pass),
    ``marginal-exact`` (pass: marginal and eta exact, Theorem 1 applies),
    ``marginal`` (inconclusive), ``unstable`` (fail); without it:
    ``theorem-1`` (pass: (8) holds and eta is exact) or ``not-sufficient``
    (inconclusive: (8) holds but eta is not exact, so only the linearization
    could decide).  These are the verdicts of ``check`` (which linearizes by
    default), except that without ``--linearize`` a sweep does not pass a point
    on condition (8) alone when Theorem 1 does not apply.

Ordering and sharding
    Grid points are the Cartesian product of the ``--grid`` options, the *last*
    grid varying fastest; a point file is read in row order.  Rows carry the
    global 0-based point ``index``; ``--shard I/N`` evaluates the points with
    ``index % N == I``, and :func:`merge` joins shard outputs back in index order.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from fractions import Fraction
from pathlib import Path
from typing import IO, Any

import numpy as np
import sympy as sp

from .checks import CheckStatus, run_checks
from .errors import IdapbcError, UsageError
from .exact import REL_TOL
from .model import System, build_system, with_annihilator
from .points import CsvPoints, Grid, GridPoints, PointSource, _shard_count
from .spec import SystemSpec
from .writers import (
    _STR_COLUMNS,
    _WRITERS,
    SCHEMA,
    SHOWN_FAILURES,
    VERDICTS,
    Column,
    Failure,
    Format,
    Require,
    Summary,
    _Failures,
    _shortfalls,
    atomic_output,
    summary_line,
    sweep_identity,
)

__all__ = [
    "DEFAULT_CHUNK",
    "SweepModel",
    "SweepOutcome",
    "SweepRequest",
    "evaluate",
    "prepare",
    "run_sweep",
]

#: Points evaluated together; memory is bounded by this, not by the number of points.
DEFAULT_CHUNK = 65536
#: Largest real part of A_cl within this relative band of zero is re-decided at 50 digits.
AMBIGUOUS_RTOL = math.sqrt(float(np.finfo(float).eps))


FloatArray = np.ndarray


# ---------------------------------------------------------------------------
# Preparation: symbolic once, compiled to numpy
# ---------------------------------------------------------------------------

#: Model checks with a vectorized per-point form.
VECTOR_CHECKS = ("M_pd", "Md_pd", "Kv_pd", "G_rank", "G_perp", "equilibrium", "invariant_gradient")
#: Checks whose outcome never depends on the numbers (decided once for the sweep).
STRUCTURAL_CHECKS = ("dimensions", "symmetry")


class Kind(StrEnum):
    """How one model check is decided in a sweep."""

    CONST = "once"  # decided by the symbolic run for every point
    VECTOR = "per-point"  # vectorized numpy test per point
    SPOT = "spot"  # sympy at the spot points only


@dataclass(frozen=True)
class CheckPlan:
    """One model check of the sweep: its id, how it is decided, and the symbolic outcome."""

    id: str
    occurrence: int
    kind: Kind
    status: CheckStatus
    detail: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form: ``{id, kind}``, plus ``status`` and ``detail`` when decided once."""
        if self.kind is not Kind.CONST:
            return {"id": self.id, "kind": self.kind.value}
        return {"id": self.id, "kind": self.kind.value, "status": self.status.value, "detail": self.detail}


@dataclass
class SweepModel:
    """A system prepared for a sweep: compiled figures and the check plan."""

    system: System
    names: tuple[str, ...]
    swept_params: tuple[str, ...]
    swept_gains: tuple[str, ...]
    gains: tuple[str, ...]
    given: bool
    fixed: dict[str, str]
    fixed_gains: dict[str, str]
    linearize: bool
    plans: tuple[CheckPlan, ...]
    all_fail: str | None
    shapes: dict[str, tuple[int, int]]
    depends: dict[str, bool]
    single_invariant: dict[str, bool]
    template: dict[tuple[str, int], CheckStatus] | None = None
    _fn: Callable[..., Any] | None = None
    _layout: list[tuple[str, int, int]] = field(default_factory=list)
    _const: FloatArray | None = None
    _syms: tuple[sp.Symbol, ...] = ()

    @property
    def n(self) -> int:
        """Number of coordinates."""
        return self.system.n

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.system.m

    @property
    def one_gain(self) -> bool:
        """True with one distinct gain."""
        return len(self.gains) == 1

    @property
    def two_by_two(self) -> bool:
        """One gain and n = 2: the paper's cases and (15) apply."""
        return self.one_gain and self.n == 2

    @property
    def spot_ids(self) -> tuple[str, ...]:
        """Ids of the checks decided only at spot points."""
        return tuple(dict.fromkeys(p.id for p in self.plans if p.kind is Kind.SPOT))

    def entries(self, values: Mapping[str, FloatArray], count: int) -> FloatArray:
        """Every compiled entry at ``count`` points, entry-major: shape ``(entries, count)``."""
        total = sum(r * c for _, r, c in self._layout)
        E = np.empty((total, count), dtype=float)
        if self._fn is None:
            assert self._const is not None
            E[:] = self._const[:, None]
        else:
            args = [np.asarray(values[str(s)], dtype=float) for s in self._syms]
            with np.errstate(all="ignore"):
                out = self._fn(*args)
            for j, v in enumerate(out):
                a = np.asarray(v)
                if np.iscomplexobj(a):
                    a = np.where(a.imag == 0, a.real, np.nan)
                E[j] = a
        return E

    def blocks(self, E: FloatArray) -> dict[str, FloatArray]:
        """Views ``(count, rows, cols)`` of the entries (each entry contiguous over points)."""
        count = E.shape[1]
        res: dict[str, FloatArray] = {}
        off = 0
        for key, r, c in self._layout:
            res[key] = E[off : off + r * c].reshape(r, c, count).transpose(2, 0, 1)
            off += r * c
        return res


def _free_in(Mx: sp.Matrix | sp.Expr, syms: set[sp.Symbol]) -> bool:
    ents = list(Mx) if isinstance(Mx, sp.MatrixBase) else [Mx]
    return any(e.free_symbols & syms for e in ents)


def _exact_text(value: float) -> str:
    """An exact rational for a float, as expression text (``--set`` accepts it)."""
    fr = Fraction(value)
    return str(fr.numerator) if fr.denominator == 1 else f"{fr.numerator}/{fr.denominator}"


def prepare(
    spec: SystemSpec,
    names: Sequence[str],
    *,
    set_: Mapping[str, str] | None = None,
    gains: Mapping[str, str] | None = None,
    linearize: bool = False,
    first_point: Mapping[str, float] | None = None,
) -> SweepModel:
    """Prepare a sweep of ``names`` over ``spec``: symbolic work once, compiled to numpy.

    Parameters
    ----------
    spec
        The system file.
    names
        Swept names: parameters of the file and/or gains of its invariants.
    set_
        Fixed ``--set NAME=VALUE`` overrides (applied before sweeping).
    gains
        Fixed ``--gain NAME=VALUE`` values (expressions of the parameters).
    linearize
        Also compile what the linearized closed loop needs.
    first_point
        The swept values at point 0 (needed when parameters are swept): the
        model checks run there once, with sympy, to plan the others.

    Raises
    ------
    UsageError
        For an unknown or doubly given name, or a ``null`` parameter not swept.
    SpecError
        When the file does not build.
    """
    set_ = dict(set_ or {})
    fixed_gains = dict(gains or {})
    params = [nm for nm, _, _ in spec.parameters]
    gain_names = list(dict.fromkeys(inv.gain for inv in spec.invariants))
    seen: set[str] = set()
    for nm in names:
        if nm in seen:
            raise UsageError(f"--grid {nm}: '{nm}' is swept twice")
        seen.add(nm)
        if nm not in params and nm not in gain_names:
            raise UsageError(
                f"--grid {nm}: unknown name '{nm}' (parameters: {', '.join(params) or '-'};"
                f" gains: {', '.join(gain_names) or '-'})"
            )
        if nm in set_:
            raise UsageError(f"--grid {nm}: '{nm}' is both swept and fixed by --set")
        if nm in fixed_gains:
            raise UsageError(f"--grid {nm}: '{nm}' is both swept and fixed by --gain")
    swept_params = tuple(nm for nm in names if nm in params)
    swept_gains = tuple(nm for nm in names if nm in gain_names)
    overrides = dict(set_)
    overrides.update({nm: "null" for nm in swept_params})
    system = with_annihilator(build_system(spec, overrides))
    syms = tuple(s for s in system.params if str(s) in swept_params)
    symset = set(syms)
    extra = [str(s) for s in system.free if s not in symset]
    if extra:
        raise UsageError(
            f"parameter(s) {', '.join(extra)} of {spec.path} are null: sweep them (--grid) or"
            " give values (--set NAME=VALUE)"
        )

    # -- gains given per point: file, --gain, swept -------------------------------
    from . import expr as expr_mod

    gain_exprs: dict[str, sp.Expr] = dict(system.gains or {})
    pnames = {str(s): s for s in system.params}
    for g, text in fixed_gains.items():
        if g not in gain_names:
            raise UsageError(
                f"--gain {g}: unknown gain '{g}' (gains of {system.name}: {', '.join(gain_names)})"
            )
        gain_exprs[g] = expr_mod.parse_expression(text, pnames, exact_decimals=True)
    for g in swept_gains:
        gain_exprs.pop(g, None)
    given_names = set(gain_exprs) | set(swept_gains)
    if given_names and given_names != set(gain_names):
        missing = [g for g in gain_names if g not in given_names]
        raise UsageError(
            f"gains given for {', '.join(sorted(given_names))} but not for {', '.join(missing)};"
            " sweep, fix (--gain) or give in the file every gain or none"
        )

    # -- the check plan -------------------------------------------------------------
    plans, inputs, template = _plan_checks(system, syms, spec, overrides, first_point)
    all_fail = next((f"{p.id}" for p in plans if p.kind is Kind.CONST and p.status is CheckStatus.FAIL), None)

    # -- compiled blocks --------------------------------------------------------------
    blocks: dict[str, sp.Matrix] = dict(inputs)
    single: dict[str, bool] = {}
    if all_fail is None:
        from .condition import condition_matrices

        cm = condition_matrices(system)
        for g in cm.gains:
            blocks[f"alpha:{g}"] = cm.alpha[g]
            single[g] = sum(inv.gain == g for inv in system.invariants) == 1
        blocks["beta"] = cm.beta
        blocks["skew"] = cm.skew
        blocks["J"] = cm.J
        if linearize:
            blocks["M"] = cm.M
            blocks["Md"] = cm.Md
            blocks["G"] = cm.G
            blocks["Gp"] = cm.G_perp
            blocks["Jg"] = cm.Jg
            Kv = sp.eye(system.m) if system.Kv is None else sp.Matrix(system.ground(system.Kv))
            blocks["Kv"] = Kv
    for g, e in gain_exprs.items():
        blocks[f"gain:{g}"] = sp.Matrix([[e.xreplace(system.param_values)]])
    model = SweepModel(
        system=system,
        names=tuple(names),
        swept_params=swept_params,
        swept_gains=swept_gains,
        gains=tuple(gain_names),
        given=bool(given_names),
        fixed=set_,
        fixed_gains=fixed_gains,
        linearize=linearize,
        plans=tuple(plans),
        all_fail=all_fail,
        shapes={k: (int(v.shape[0]), int(v.shape[1])) for k, v in blocks.items()},
        depends={k: _free_in(v, symset) for k, v in blocks.items()},
        single_invariant=single,
        template=template,
    )
    _compile(model, blocks, syms)
    return model


def _check_inputs(system: System) -> dict[str, sp.Matrix]:
    """The matrices at q_d that the vectorized model checks read."""
    s = system
    assert s.G_perp is not None
    Md_any = s.Md if s.Md is not None else s.Md_inv
    assert Md_any is not None
    gradV = sp.Matrix([sp.diff(s.V, x) for x in s.q])
    out = {
        "M": sp.Matrix(s.ground(s.M)),
        "Md_any": sp.Matrix(s.ground(Md_any)),
        "G": sp.Matrix(s.ground(s.G)),
        "Gp": sp.Matrix(s.ground(s.G_perp)),
        "gradV": sp.Matrix(s.ground(gradV)).T,
        "eqv": sp.Matrix(s.ground(s.G_perp * gradV)).T,
    }
    if s.Kv is not None:
        out["Kv_sym"] = sp.Matrix(s.ground((s.Kv + s.Kv.T) / 2))
    for i, inv in enumerate(s.invariants):
        out[f"gradz:{i}"] = sp.Matrix(s.ground(sp.Matrix([sp.diff(inv.expr, x) for x in s.q]))).T
    return out


def _vector_input(check_id: str, occurrence: int) -> tuple[str, ...]:
    return {
        "M_pd": ("M",),
        "Md_pd": ("Md_any",),
        "Kv_pd": ("Kv_sym",),
        "G_rank": ("G",),
        "G_perp": ("Gp",),
        "equilibrium": ("eqv", "gradV"),
        "invariant_gradient": (f"gradz:{occurrence}",),
    }.get(check_id, ())


def _statuses(checks: Sequence[Any]) -> dict[tuple[str, int], CheckStatus]:
    out: dict[tuple[str, int], CheckStatus] = {}
    count: dict[str, int] = {}
    for c in checks:
        occ = count.get(c.id, 0)
        count[c.id] = occ + 1
        out[(c.id, occ)] = c.status
    return out


def _plan_checks(
    system: System,
    syms: tuple[sp.Symbol, ...],
    spec: SystemSpec,
    overrides: Mapping[str, str],
    first_point: Mapping[str, float] | None,
) -> tuple[list[CheckPlan], dict[str, sp.Matrix], dict[tuple[str, int], CheckStatus] | None]:
    """Which model checks run once, per point (numpy) or at spot points (sympy).

    The list of checks comes from ``run_checks`` on the system at the first
    point (numbers: seeded, reproducible), not on the free-symbol system, whose
    ``simplify`` runs under a time budget and could decide differently from one
    run (or shard) to the next.  A check's kind depends only on its id and on
    whether its inputs contain swept symbols.
    """
    symset = set(syms)
    template: dict[tuple[str, int], CheckStatus] | None = None
    if syms:
        if first_point is None:
            raise ValueError("prepare() needs first_point when parameters are swept")
        at = dict(overrides)
        at.update({str(s): _exact_text(float(first_point[str(s)])) for s in syms})
        try:
            checks = run_checks(build_system(spec, at))
            template = _statuses(checks)
        except IdapbcError:
            raise
        except Exception:  # noqa: BLE001 - sympy failure at that point: plan from the free system
            try:
                checks = run_checks(system)
            except Exception as exc:  # noqa: BLE001
                shown = ", ".join(f"{k} = {v:.6g}" for k, v in first_point.items())
                raise IdapbcError(
                    f"the model checks cannot be run at the first point ({shown}) nor with free parameters: {exc}"
                ) from None
    else:
        checks = run_checks(system)
    dims_ok = all(c.status is not CheckStatus.FAIL for c in checks if c.id == "dimensions")
    inputs = _check_inputs(system) if dims_ok else {}
    plans: list[CheckPlan] = []
    count: dict[str, int] = {}
    for c in checks:
        occ = count.get(c.id, 0)
        count[c.id] = occ + 1
        keys = _vector_input(c.id, occ)
        vectorizable = bool(keys) and all(k in inputs for k in keys)
        if vectorizable and any(_free_in(inputs[k], symset) for k in keys):
            kind = Kind.VECTOR
        elif not syms or c.id in STRUCTURAL_CHECKS or vectorizable:
            kind = Kind.CONST
        else:
            kind = Kind.SPOT
        plans.append(CheckPlan(c.id, occ, kind, c.status, c.detail))
    used = {k for p in plans if p.kind is Kind.VECTOR for k in _vector_input(p.id, p.occurrence)}
    return plans, {k: v for k, v in inputs.items() if k in used}, template


def _compile(model: SweepModel, blocks: Mapping[str, sp.Matrix], syms: tuple[sp.Symbol, ...]) -> None:
    layout: list[tuple[str, int, int]] = []
    flat: list[sp.Expr] = []
    for key, Mx in blocks.items():
        r, c = int(Mx.shape[0]), int(Mx.shape[1])
        layout.append((key, r, c))
        flat.extend(Mx[i, j] for i in range(r) for j in range(c))
    model._layout = layout
    model._syms = syms
    if not syms:
        # Nothing swept but gains: numbers rounded once from the exact values, as check does.
        model._const = np.array([_to_float(e) for e in flat], dtype=float)
        return
    model._fn = sp.lambdify(list(syms), flat, modules="numpy", dummify=True, cse=True)


def _to_float(e: sp.Expr) -> float:
    v = complex(sp.N(e, 30))
    return v.real if v.imag == 0 else math.nan


# ---------------------------------------------------------------------------
# Vectorized linear algebra
# ---------------------------------------------------------------------------


def _sym(X: FloatArray) -> FloatArray:
    return (X + np.swapaxes(X, -1, -2)) / 2


def _eigvalsh(X: FloatArray) -> FloatArray:
    """Ascending eigenvalues of the symmetric parts of a stack ``(N, n, n)``."""
    n = X.shape[-1]
    if n == 1:
        return X[:, :, 0].copy()
    if n == 2:
        a, d = X[:, 0, 0], X[:, 1, 1]
        b = (X[:, 0, 1] + X[:, 1, 0]) / 2
        mean = (a + d) / 2
        r = np.hypot((a - d) / 2, b)
        out = np.empty((X.shape[0], 2))
        np.subtract(mean, r, out=out[:, 0])
        np.add(mean, r, out=out[:, 1])
        return out
    Y = _sym(X)
    bad = ~_finite_rows(Y.reshape(Y.shape[0], -1))
    if bad.any():
        Y = Y.copy()
        Y[bad] = 0.0
    ev = np.linalg.eigvalsh(Y)
    ev[bad] = np.nan
    return ev


def _positive_definite(X: FloatArray) -> FloatArray:
    """``exact.positive_definite`` on floats: ``lam_min > REL_TOL max|lam|``."""
    ev = _eigvalsh(X)
    scale = _max_abs_cols(ev)
    scale = np.where(scale > 0, scale, 1.0)
    with np.errstate(invalid="ignore"):
        return ev[:, 0] > REL_TOL * scale


def _rank(X: FloatArray) -> FloatArray:
    bad = ~_finite_rows(X.reshape(X.shape[0], -1))
    Y = np.where(bad[:, None, None], 0.0, X)
    r = np.linalg.matrix_rank(Y)
    return np.where(bad, -1, r)


def _max_abs_cols(F: FloatArray) -> FloatArray:
    """Row-wise max |F| of an ``(N, k)`` array, one column at a time (fast for small k)."""
    out = np.abs(F[:, 0])
    for j in range(1, F.shape[1]):
        np.maximum(out, np.abs(F[:, j]), out=out)
    return out


def _max_abs(X: FloatArray) -> FloatArray:
    """Max |entry| of each matrix of a stack ``(N, r, c)``."""
    N, r, c = X.shape
    out = np.abs(X[:, 0, 0])
    for i in range(r):
        for j in range(c):
            if i or j:
                np.maximum(out, np.abs(X[:, i, j]), out=out)
    return out


def _finite_rows(F: FloatArray) -> FloatArray:
    """Rows of ``(N, k)`` with every entry finite (``x * 0`` is 0 only for finite x)."""
    with np.errstate(invalid="ignore"):
        return np.asarray((F * 0.0) @ np.ones(F.shape[1]) == 0.0)


def _sumsq(X: FloatArray) -> FloatArray:
    return np.asarray(np.einsum("nij,nij->n", X, X))


def _scale_of(X: FloatArray) -> FloatArray:
    """classify._scale: the largest entry in magnitude, or 1 when all are zero."""
    s = _max_abs(X)
    return np.where(s > 0, s, 1.0)


def _sign(x: FloatArray, scale: FloatArray | float) -> FloatArray:
    """exact.sign_of on floats: 0 within ``REL_TOL * scale``."""
    tol = REL_TOL * np.maximum(scale, 1e-300)
    return (x > tol).view(np.int8) - (x < -tol).view(np.int8)


def exact_bound_batch(A: FloatArray, B: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The null-space / Schur-complement bound of MATH.md on a stack of pairs.

    Returns ``(feasible, kstar)``: ``kA + B > 0`` iff ``k > kstar`` where feasible
    (``kstar`` is NaN where not).  Points are grouped by the numerical rank of A
    (tolerance of :func:`idapbc_cli.classify.exact_bound`).
    """
    N, n, _ = A.shape
    feas = np.zeros(N, dtype=bool)
    kstar = np.full(N, np.nan)
    ok = _finite_rows(A.reshape(N, -1)) & _finite_rows(B.reshape(N, -1))
    if not ok.any():
        return feas, kstar
    idx_ok = np.flatnonzero(ok)
    w, V = np.linalg.eigh(_sym(A[idx_ok]))
    Bo = _sym(B[idx_ok])
    sc = _scale_of(Bo)
    tol = REL_TOL * np.maximum(1.0, np.max(np.abs(w), axis=1))
    rank = np.sum(w > tol[:, None], axis=1)
    for rr in np.unique(rank):
        sel = np.flatnonzero(rank == rr)
        if rr == 0:
            continue  # alpha = 0: the model check invariant_gradient has failed
        Vn, Vr, lam = V[sel][:, :, : n - rr], V[sel][:, :, n - rr :], w[sel][:, n - rr :]
        Bs = Bo[sel]
        BR = Bs @ Vr
        S0 = np.swapaxes(Vr, 1, 2) @ BR
        good = np.ones(len(sel), dtype=bool)
        if n - rr:
            BNN = np.swapaxes(Vn, 1, 2) @ Bs @ Vn
            ev = np.linalg.eigvalsh(BNN)
            good = ev[:, 0] > REL_TOL * sc[sel]
            if good.any():
                NBR = np.swapaxes(Vn[good], 1, 2) @ BR[good]
                S0[good] = S0[good] - np.swapaxes(NBR, 1, 2) @ np.linalg.solve(BNN[good], NBR)
        if not good.any():
            continue
        Li = lam[good] ** -0.5
        Mx = -Li[:, :, None] * S0[good] * Li[:, None, :]
        ks = np.linalg.eigvalsh(_sym(Mx))[:, -1]
        tgt = idx_ok[sel[good]]
        feas[tgt] = True
        kstar[tgt] = ks
    return feas, kstar


def finsler_batch(alphas: Sequence[FloatArray], B: FloatArray) -> FloatArray:
    """Finsler's test on a stack: beta positive definite on the common null space of the alphas."""
    N, n, _ = B.shape
    S = np.concatenate(list(alphas), axis=1)
    feas = np.zeros(N, dtype=bool)
    ok = _finite_rows(S.reshape(N, -1)) & _finite_rows(B.reshape(N, -1))
    if not ok.any():
        return feas
    idx_ok = np.flatnonzero(ok)
    _, sv, vt = np.linalg.svd(S[idx_ok])
    Bo = _sym(B[idx_ok])
    sc = _scale_of(Bo)
    tol = REL_TOL * np.maximum(1.0, sv[:, 0]) * n
    rank = np.sum(sv > tol[:, None], axis=1)
    for rr in np.unique(rank):
        sel = np.flatnonzero(rank == rr)
        if rr >= n:
            feas[idx_ok[sel]] = True
            continue
        Nn = vt[sel][:, rr:, :]
        R = Nn @ Bo[sel] @ np.swapaxes(Nn, 1, 2)
        ev = np.linalg.eigvalsh(R)
        feas[idx_ok[sel]] = ev[:, 0] > REL_TOL * sc[sel]
    return feas


def per_gain_infimum_np(alphas: Sequence[FloatArray], B: FloatArray) -> list[float | None]:
    """classify.per_gain_infimum on floats for one point: the lower bound of each gain (>= 0)."""
    n = B.shape[0]
    out: list[float | None] = []
    for i, ai in enumerate(alphas):
        others = [a for j, a in enumerate(alphas) if j != i]
        if others:
            A = np.vstack(others)
            _, sv, vt = np.linalg.svd(A)
            rank = int((sv > REL_TOL * max(1.0, sv[0] if sv.size else 1.0) * n).sum())
            Nn = vt[rank:].T
        else:
            Nn = np.eye(n)
        if Nn.shape[1] == 0:
            out.append(0.0)
            continue
        a_r, b_r = Nn.T @ ai @ Nn, Nn.T @ B @ Nn
        if float(np.max(np.abs(a_r))) <= REL_TOL * max(1.0, float(np.max(np.abs(ai)))):
            pd = bool(_positive_definite(b_r[None])[0])
            out.append(0.0 if pd else None)
            continue
        feas, ks = exact_bound_batch(a_r[None], b_r[None])
        out.append(max(float(ks[0]), 0.0) + 0.0 if feas[0] else None)  # + 0.0: no -0.0
    return out


# ---------------------------------------------------------------------------
# Evaluation of one chunk
# ---------------------------------------------------------------------------

#: Reasons other than ``model:<id>`` (see the module docstring).
REASONS = (
    "infeasible", "lmi-inconclusive", "gains-violate", "hurwitz", "marginal-exact",
    "marginal", "unstable", "theorem-1", "not-sufficient",
)
LIN_VERDICTS = ("hurwitz", "marginal", "unstable")
LMI_OUTCOMES = ("feasible", "infeasible", "inconclusive")
_CASE_NAMES = ("A1", "A2", "A3", "PD", "infeasible")  # bit k is _CASE_NAMES[k]
#: ``cases`` categories: code ``bits - 1`` for bits 1..31, every case that holds.
CASES_CATS = tuple(";".join(nm for k, nm in enumerate(_CASE_NAMES) if b >> k & 1) for b in range(1, 32))
#: ``case`` code (the first case that holds) by bits, -1 for none.
_FIRST_CASE = np.array([-1] + [min(k for k in range(5) if b >> k & 1) for b in range(1, 32)], dtype=np.int16)
_WARNING_NAMES = ("eta-not-exact", "alpha-diagonal-zero")  # bit k
WARNING_CATS = tuple(";".join(nm for k, nm in enumerate(_WARNING_NAMES) if b >> k & 1) for b in range(1, 4))


def column_names(model: SweepModel) -> list[str]:
    """The header, in order (fixed for a sweep)."""
    cols = ["index"]
    fixed = set(_figure_columns(model))
    cols += [nm if nm not in fixed else f"sweep_{nm}" for nm in model.names]
    cols += _figure_columns(model)
    return cols


def _figure_columns(model: SweepModel) -> list[str]:
    cols = ["verdict", "reason", "feasible"]
    if model.two_by_two:
        cols += ["case", "cases", "rho"]
    cols += [f"bound_{g}" for g in model.gains]
    if model.two_by_two:
        cols.append("bound15")
    cols.append("eta_skew_norm")
    if model.given:
        cols += ["min_eig", "gains_ok"]
    if not model.one_gain:
        cols += ["lmi", *[f"lmi_{g}" for g in model.gains]]
    if model.linearize:
        cols += [*[f"probe_{g}" for g in model.gains], "max_re", "linearization"]
    cols += ["failed_check", "warnings"]
    if model.spot_ids:
        cols.append("unchecked")
    return cols


def _categories(model: SweepModel) -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray, np.ndarray]:
    """(failed_check cats, reason cats, failed code per plan, reason code per plan)."""
    ids = tuple(dict.fromkeys([*(p.id for p in model.plans), "finite"]))
    reasons = (*REASONS, *(f"model:{i}" for i in ids))
    fail_code = np.array([ids.index(p.id) for p in model.plans] + [ids.index("finite")], dtype=np.int16)
    reason_code = np.array([len(REASONS) + int(c) for c in fail_code], dtype=np.int16)
    return ids, reasons, fail_code, reason_code


def _spot_statuses(model: SweepModel, values: Mapping[str, float]) -> dict[tuple[str, int], CheckStatus]:
    """run_checks at one point (sympy, exact rationals of the floats); empty if it fails."""
    overrides = dict(model.fixed)
    overrides.update({nm: _exact_text(values[nm]) for nm in model.swept_params})
    try:
        return _statuses(run_checks(build_system(model.system.spec, overrides)))
    except Exception:  # noqa: BLE001 - also sympy internals: leave the point unchecked
        return {}


def evaluate(
    model: SweepModel,
    index: np.ndarray,
    values: Mapping[str, FloatArray],
    spot: Mapping[int, Mapping[tuple[str, int], CheckStatus]] | None = None,
) -> list[Column]:
    """Evaluate one chunk of points; returns the output columns in header order.

    Parameters
    ----------
    model
        From :func:`prepare`.
    index
        Global point indices (int64, ascending).
    values
        Swept name -> values at those points.
    spot
        Model-check statuses computed with sympy at some of the points (by index).
    """
    N = len(index)
    E = model.entries(values, N)
    blk = model.blocks(E)
    gains = model.gains
    ids, reasons, plan_fail, plan_reason = _categories(model)
    R = {r: k for k, r in enumerate(reasons)}
    spot = spot or {}
    spot_at = {ix: at for ix in spot if (at := _find(index, ix)) is not None}

    # -- model checks, in the order of run_checks ---------------------------------
    first_fail = np.full(N, -1, dtype=np.int64)
    for j, p in enumerate(model.plans):
        if p.kind is Kind.CONST:
            if p.status is CheckStatus.FAIL:
                first_fail[first_fail < 0] = j
            continue
        if p.kind is Kind.VECTOR:
            bad = ~_vector_check(p, blk)
        else:
            bad = np.zeros(N, dtype=bool)
            for ix, at in spot_at.items():
                if spot[ix].get((p.id, p.occurrence)) is CheckStatus.FAIL:
                    bad[at] = True
        first_fail[(first_fail < 0) & bad] = j
    model_ok = first_fail < 0
    finite = np.isfinite(E).all(axis=0)
    nonfinite = model_ok & ~finite
    first_fail[nonfinite] = len(model.plans)  # the 'finite' pseudo-check
    failed = np.where(first_fail >= 0, plan_fail[first_fail], -1).astype(np.int16)
    reason = np.where(first_fail >= 0, plan_reason[first_fail], -1).astype(np.int16)
    verdict = np.where(first_fail >= 0, 1, -1).astype(np.int8)
    live = first_fail < 0

    cols: dict[str, Column] = {}

    def put(name: str, kind: str, vals: np.ndarray, cats: tuple[str, ...] = ()) -> None:
        cols[name] = Column(name, kind, vals, cats)

    feasible = np.full(N, -1, dtype=np.int8)
    bounds = {g: np.full(N, np.nan) for g in gains}
    warn = np.zeros(N, dtype=np.int16)

    if model.all_fail is None:
        _figures(model, blk, values, N, live, put, R, verdict, reason, feasible, bounds, warn)
    put("verdict", "cat", verdict, VERDICTS)
    put("reason", "cat", reason, reasons)
    put("feasible", "tri", feasible)
    for g, b in bounds.items():
        put(f"bound_{g}", "float", b)
    put("failed_check", "cat", failed, ids)
    put("warnings", "cat", (warn - 1).astype(np.int16), WARNING_CATS)
    if model.spot_ids:
        unchecked = np.zeros(N, dtype=np.int16)
        for at in spot_at.values():
            unchecked[at] = -1
        put("unchecked", "cat", unchecked, (";".join(model.spot_ids),))
    return _ordered(model, index, values, cols)


def _figures(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    values: Mapping[str, FloatArray],
    N: int,
    live: np.ndarray,
    put: Callable[..., None],
    R: Mapping[str, int],
    verdict: np.ndarray,
    reason: np.ndarray,
    feasible: np.ndarray,
    bounds: dict[str, FloatArray],
    warn: np.ndarray,
) -> None:
    """Condition (8), the bounds, the given gains and the linearization (in place)."""
    gains = model.gains
    alphas = [blk[f"alpha:{g}"] for g in gains]
    beta = blk["beta"]
    gain_vals: dict[str, FloatArray] = {}
    if model.given:
        for g in gains:
            gain_vals[g] = np.asarray(values[g], float) if g in model.swept_gains else blk[f"gain:{g}"][:, 0, 0]

    with np.errstate(all="ignore"):
        skew_norm = np.sqrt(_sumsq(blk["skew"]))
        jscale = np.maximum(_max_abs(blk["J"]), 1e-300)
    skew_nonzero = skew_norm > REL_TOL * jscale
    warn |= (live & skew_nonzero).astype(np.int16)

    # -- feasibility and bounds ---------------------------------------------------
    lmi_code = np.full(N, -1, dtype=np.int16)
    lmi_gains = {g: np.full(N, np.nan) for g in gains}
    with np.errstate(all="ignore"):
        if model.one_gain:
            g = gains[0]
            A = alphas[0]
            if model.two_by_two:
                figs = _two_by_two(A, beta, rank_one=model.single_invariant.get(g, False))
                bits = np.where(live, figs["cases"], 0)
                put("rho", "float", np.where(live, figs["rho"], np.nan))
                put("bound15", "float", np.where(live, figs["bound15"], np.nan))
                put("case", "cat", _FIRST_CASE[bits], _CASE_NAMES)
                put("cases", "cat", (bits - 1).astype(np.int16), CASES_CATS)
                feas, kstar = figs["feasible"], figs["kstar"]
                zero_diag = (np.abs(A[:, 0, 0]) <= REL_TOL) | (np.abs(A[:, 1, 1]) <= REL_TOL)
                warn |= (2 * (live & zero_diag)).astype(np.int16)
            else:
                feas, kstar = exact_bound_batch(A, beta)
            feasible[live] = feas[live]
            bounds[g][:] = np.where(live & feas, np.maximum(kstar, 0.0) + 0.0, np.nan)
        else:
            feas = finsler_batch(alphas, beta)
            feasible[live] = feas[live]
            from .lmi import LmiOutcome, Objective, solve_lmi

            for k in np.flatnonzero(live & feas).tolist():
                res = solve_lmi([a[k] for a in alphas], beta[k], Objective.MIN_GAIN, with_infimum=False)
                lmi_code[k] = LMI_OUTCOMES.index(res.outcome.value)
                if res.gains is not None:
                    for name, val in zip(gains, res.gains, strict=True):
                        lmi_gains[name][k] = val
                if res.outcome is LmiOutcome.FEASIBLE:
                    for name, lo in zip(gains, per_gain_infimum_np([a[k] for a in alphas], beta[k]), strict=True):
                        if lo is not None:
                            bounds[name][k] = lo
                elif res.outcome is LmiOutcome.INFEASIBLE:
                    feasible[k] = 0
                else:
                    feasible[k] = -1

    def decide(mask: np.ndarray, v: int, why: str) -> None:
        verdict[mask] = v
        reason[mask] = R[why]

    decide(live & (feasible == 0), 1, "infeasible")
    decide(live & (feasible == -1), 2, "lmi-inconclusive")
    ok8 = live & (feasible == 1)

    # -- given gains -----------------------------------------------------------------
    if model.given:
        C = beta.copy()
        for g, a in zip(gains, alphas, strict=True):
            C = C + gain_vals[g][:, None, None] * a
        with np.errstate(all="ignore"):
            ev = _eigvalsh(C)
        scale = _max_abs_cols(ev)
        gains_ok = ev[:, 0] > REL_TOL * np.where(scale > 0, scale, 1.0)
        put("min_eig", "float", np.where(live, ev[:, 0], np.nan))
        put("gains_ok", "tri", np.where(live, gains_ok, -1).astype(np.int8))
        decide(ok8 & ~gains_ok, 1, "gains-violate")
        ok8 &= gains_ok

    # -- probe and linearization ------------------------------------------------------
    if model.linearize:
        probe = _probe(model, gain_vals, bounds, lmi_gains)
        lin = np.full(N, -1, dtype=np.int16)
        max_re = np.full(N, np.nan)
        sel = np.flatnonzero(ok8)
        if sel.size:
            lv, mr = _linearize(model, blk, alphas, probe, sel)
            lin[sel] = lv
            max_re[sel] = mr
        for g in gains:
            put(f"probe_{g}", "float", np.where(ok8, probe[g], np.nan))
        put("max_re", "float", max_re)
        put("linearization", "cat", lin, LIN_VERDICTS)
        decide(ok8 & (lin == 0), 0, "hurwitz")
        decide(ok8 & (lin == 2), 1, "unstable")
        decide(ok8 & (lin == 1) & ~skew_nonzero, 0, "marginal-exact")
        decide(ok8 & (lin == 1) & skew_nonzero, 2, "marginal")
    else:
        decide(ok8 & ~skew_nonzero, 0, "theorem-1")
        decide(ok8 & skew_nonzero, 2, "not-sufficient")

    put("eta_skew_norm", "float", np.where(live, skew_norm, np.nan))
    if not model.one_gain:
        put("lmi", "cat", lmi_code, LMI_OUTCOMES)
        for g in gains:
            put(f"lmi_{g}", "float", lmi_gains[g])


def _find(index: np.ndarray, ix: int) -> int | None:
    k = int(np.searchsorted(index, ix))
    return k if k < len(index) and int(index[k]) == ix else None


def _ordered(
    model: SweepModel, index: np.ndarray, values: Mapping[str, FloatArray], cols: Mapping[str, Column]
) -> list[Column]:
    out = [Column("index", "int", np.asarray(index, dtype=np.int64))]
    header = column_names(model)
    for nm, col in zip(model.names, header[1 : 1 + len(model.names)], strict=True):
        out.append(Column(col, "float", np.asarray(values[nm], dtype=float)))
    N = len(index)
    for nm in header[1 + len(model.names) :]:
        c = cols.get(nm)
        if c is None:  # a figure column not reached (every point failed a model check)
            if nm == "gains_ok":
                c = Column(nm, "tri", np.full(N, -1, dtype=np.int8))
            elif nm in _STR_COLUMNS:
                c = Column(nm, "cat", np.full(N, -1, dtype=np.int16), ())
            else:
                c = Column(nm, "float", np.full(N, np.nan))
        out.append(c)
    return out


def _vector_check(p: CheckPlan, blk: Mapping[str, FloatArray]) -> FloatArray:
    """True where the model check passes."""
    with np.errstate(all="ignore"):
        if p.id == "M_pd":
            return _positive_definite(blk["M"])
        if p.id == "Md_pd":
            return _positive_definite(blk["Md_any"])
        if p.id == "Kv_pd":
            return _positive_definite(blk["Kv_sym"])
        if p.id == "G_rank":
            G = blk["G"]
            return _rank(G) == G.shape[2]
        if p.id == "G_perp":
            Gp = blk["Gp"]
            return _rank(Gp) == Gp.shape[1]
        if p.id == "equilibrium":
            scale = np.maximum(1.0, _max_abs(blk["gradV"]))
            v = _max_abs(blk["eqv"])
            return v <= REL_TOL * scale
        if p.id == "invariant_gradient":
            gz = blk[f"gradz:{p.occurrence}"]
            return (_max_abs(gz) > REL_TOL) & _finite_rows(gz[:, 0, :])
    raise AssertionError(p.id)  # pragma: no cover


def _two_by_two(A: FloatArray, B: FloatArray, *, rank_one: bool) -> dict[str, FloatArray]:
    """classify_2x2 and the exact bound, vectorized (float decisions)."""
    a1, a2, a3 = A[:, 0, 0], A[:, 0, 1], A[:, 1, 1]
    b1, b2, b3 = B[:, 0, 0], B[:, 0, 1], B[:, 1, 1]
    rho = a1 * b3 + a3 * b1 - 2 * a2 * b2
    det = b1 * b3 - b2 * b2
    sc = _scale_of(B)
    sa = _scale_of(A)
    s_b1, s_b3 = _sign(b1, sc), _sign(b3, sc)
    s_det, s_prod = _sign(det, sc * sc), _sign(b1 * b3, sc * sc)
    s_rho = _sign(rho, sc * sa)
    pd = (s_det > 0) & (s_b1 > 0)
    nd = (s_det > 0) & (s_b1 < 0)
    rest = ~pd & ~nd
    c1 = rest & (s_b1 <= 0) & (s_b3 <= 0) & (s_det <= 0)
    c2 = rest & (s_b1 >= 0) & (s_b3 >= 0) & (s_det <= 0)
    c3 = rest & (s_prod <= 0)
    cases = c1 * 1 + c2 * 2 + c3 * 4 + pd * 8 + nd * 16
    det_term = (b2 * b2 - b1 * b3) / rho
    use13 = c1 | c3
    t1 = np.where(use13 & (np.abs(a1) > REL_TOL), -b1 / a1, -np.inf)
    t3 = np.where(use13 & (np.abs(a3) > REL_TOL), -b3 / a3, -np.inf)
    b15 = np.maximum(np.maximum(t1, t3), det_term)
    b15 = np.where(pd, 0.0, b15)
    b15 = np.where((s_rho > 0) & ~nd, np.maximum(b15, 0.0) + 0.0, np.nan)
    if rank_one:
        # alpha = g g^T, w = (g2, -g1) spans null(alpha): rho = w^T beta w, |w|^2 = tr alpha.
        tr = a1 + a3
        feasible = rho / tr > REL_TOL * sc
        tab = a1 * b1 + 2 * a2 * b2 + a3 * b3  # g^T beta g
        gbw = a2 * b1 + (a3 - a1) * b2 - a2 * b3  # g^T beta w
        S0 = tab / tr - gbw * gbw / (tr * rho)
        kstar = np.where(feasible, -S0 / tr, np.nan)
    else:
        feasible, kstar = exact_bound_batch(A, B)
    return {"rho": rho, "cases": cases, "bound15": b15, "feasible": feasible, "kstar": kstar}


def _probe(
    model: SweepModel,
    gain_vals: Mapping[str, FloatArray],
    bounds: Mapping[str, FloatArray],
    lmi_gains: Mapping[str, FloatArray],
) -> dict[str, FloatArray]:
    """check._probe per point: the given gains, twice the bound (1 at 0), or twice the LMI gains."""
    if model.given:
        return {g: np.asarray(gain_vals[g], float) for g in model.gains}
    if not model.one_gain:
        return {g: np.where(lmi_gains[g] > 1e-9, 2 * lmi_gains[g], 1.0) for g in model.gains}
    out = {}
    for g in model.gains:
        lo = np.nan_to_num(bounds[g], nan=0.0)
        out[g] = np.where(lo > 0, 2 * lo, 1.0)
    return out


def _linearize(
    model: SweepModel,
    blk: Mapping[str, FloatArray],
    alphas: Sequence[FloatArray],
    probe: Mapping[str, FloatArray],
    sel: np.ndarray,
) -> tuple[np.ndarray, FloatArray]:
    """A_cl batched, float eigenvalues, and 50 digits where the sign is not clear.

    Returns the verdict codes (index into :data:`LIN_VERDICTS`) and the largest real parts.
    """
    from .closed_loop import assess, linearize

    n = model.n
    M, Md, G, Gp, Jg, Kv = (np.ascontiguousarray(blk[k][sel]) for k in ("M", "Md", "G", "Gp", "Jg", "Kv"))
    H = np.zeros_like(M)
    for g, a in zip(model.gains, alphas, strict=True):
        H = H + probe[g][sel][:, None, None] * a[sel]
    eye = np.broadcast_to(np.eye(n), M.shape)
    Minv = np.linalg.solve(M, eye)
    Mdinv = np.linalg.solve(Md, eye)
    Gt = np.swapaxes(Gp, 1, 2)
    D = Gt @ np.linalg.solve(Gp @ Gt, Jg)
    A = np.zeros((len(sel), 2 * n, 2 * n))
    A[:, :n, n:] = Minv
    A[:, n:, :n] = -(Md @ Minv @ H + D)
    A[:, n:, n:] = -(G @ Kv @ np.swapaxes(G, 1, 2) @ Mdinv)
    ev = np.linalg.eigvals(A)
    mre = np.max(ev.real, axis=1)
    band = AMBIGUOUS_RTOL * np.maximum(1.0, np.linalg.norm(A.reshape(len(sel), -1), axis=1))
    codes = np.where(mre > band, 2, 0).astype(np.int16)
    for k in np.flatnonzero(np.abs(mre) <= band).tolist():
        gains_k = {g: float(probe[g][sel[k]]) for g in model.gains}
        Ak = linearize(M[k], Md[k], G[k], Gp[k], Jg[k], H[k], Kv[k])
        lin = assess(Ak, gains_k, Kv[k])
        codes[k] = LIN_VERDICTS.index(lin.verdict.value)
        mre[k] = lin.max_real_part
    return codes, mre


# ---------------------------------------------------------------------------
# Orchestration
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SweepRequest:
    """What ``idapbc sweep`` was asked to do."""

    path: Path
    grids: tuple[Grid, ...] = ()
    points: Path | None = None
    set_: Mapping[str, str] = field(default_factory=dict)
    gains: Mapping[str, str] = field(default_factory=dict)
    linearize: bool = False
    fmt: Format = Format.CSV
    output: Path | None = None
    shard: tuple[int, int] = (0, 1)
    require: Require | None = None
    chunk: int = DEFAULT_CHUNK
    spot: int = 3


@dataclass(frozen=True)
class SweepOutcome:
    """What a sweep did: the summary and the points that fell short of ``--require``."""

    system: str
    total: int
    evaluated: int
    summary: dict[str, Any]
    failures: tuple[Failure, ...]
    failure_count: int
    output: Path | None
    spot_points: tuple[int, ...]

    @property
    def exit_code(self) -> int:
        """1 when ``--require`` is not met, else 0."""
        return 1 if self.failure_count else 0


def _source(req: SweepRequest) -> PointSource:
    if req.grids and req.points is not None:
        raise UsageError("give --grid or --points, not both")
    if req.points is not None:
        return CsvPoints(req.points)
    return GridPoints(req.grids)


def _spot_indices(total: int, count: int) -> tuple[int, ...]:
    if count <= 0 or total <= 0:
        return ()
    if count == 1:
        return (0,)
    picks = {round(k * (total - 1) / (count - 1)) for k in range(count)}
    return tuple(sorted(picks))


def _meta(req: SweepRequest, model: SweepModel, source: PointSource) -> dict[str, Any]:
    return {
        "schema": SCHEMA,
        "system": model.system.name,
        "file": str(req.path),
        "swept": list(model.names),
        "source": source.source_dict(),
        "description": source.describe(),
        "points": source.total,
        "fixed": {**dict(model.fixed), **dict(model.fixed_gains)},
        "linearize": model.linearize,
        "tolerance": REL_TOL,
        "checks": [p.as_dict() for p in model.plans],
        "columns": column_names(model),
        "sweep": sweep_identity(
            req.path, source.source_dict(), req.points, {"set": dict(req.set_), "gains": dict(req.gains),
            "linearize": req.linearize, "spot": req.spot}, req.shard, source.total,
            _shard_count(source.total, req.shard),
        ),  # fmt: skip
    }


def run_sweep(req: SweepRequest, *, progress: Callable[[int, int], None] | None = None,
              stdout: IO[str] | None = None) -> SweepOutcome:
    """Run a sweep end to end: prepare, evaluate chunk by chunk, stream the output.

    Parameters
    ----------
    req
        The request (grids or a point file, output, shard, ...).
    progress
        Called with ``(points done, points in this shard)`` after each chunk.
    stdout
        Where the output goes without ``req.output`` (default ``sys.stdout``).

    Returns
    -------
    SweepOutcome

    Raises
    ------
    IdapbcError
        For invalid input (exit code 2); the output file is then not created.
    """
    from .spec import load_spec

    if req.chunk < 1:
        raise UsageError(f"--chunk {req.chunk}: expected a positive number of points")
    source = _source(req)
    spec = load_spec(req.path)
    first = next(_values_at(source, [0]))[1]
    model = prepare(spec, source.names, set_=req.set_, gains=req.gains, linearize=req.linearize, first_point=first)
    total = source.total
    mine = _shard_count(total, req.shard)
    spots = _spot_indices(total, req.spot) if model.spot_ids else ()
    spots_mine = [ix for ix in spots if ix % req.shard[1] == req.shard[0]]
    spot_status: dict[int, Mapping[tuple[str, int], CheckStatus]] = {}
    if spots_mine:
        for ix, point in _values_at(source, spots_mine):
            st = model.template if ix == 0 and model.template is not None else _spot_statuses(model, point)
            if st:
                spot_status[ix] = st
    summary = Summary()
    failures = _Failures()
    columns = column_names(model)
    done = 0
    with atomic_output(req.output, stdout) as out:
        writer = _WRITERS[req.fmt](out, columns)
        writer.begin(_meta(req, model, source))
        for idx, vals in source.chunks(req.shard, req.chunk):
            local = {ix: st for ix, st in spot_status.items() if idx[0] <= ix <= idx[-1]}
            cols = evaluate(model, idx, vals, local)
            writer.rows(cols)
            summary.add_columns(cols)
            if req.require is not None:
                _collect(cols, model, req.require, failures)
            done += len(idx)
            if progress is not None:
                progress(done, mine)
        writer.end(summary.as_dict())
    return SweepOutcome(
        system=model.system.name,
        total=total,
        evaluated=done,
        summary=summary.as_dict(),
        failures=tuple(failures.shown),
        failure_count=failures.count,
        output=req.output,
        spot_points=tuple(spots),
    )


def _values_at(source: PointSource, indices: Sequence[int]) -> Iterator[tuple[int, dict[str, float]]]:
    if isinstance(source, GridPoints):
        at = source.at(np.array(indices, dtype=np.int64))
        for k, ix in enumerate(indices):
            yield ix, {nm: float(v[k]) for nm, v in at.items()}
        return
    wanted = set(indices)
    for idx, chunk in source.chunks((0, 1), DEFAULT_CHUNK):
        for k, ix in enumerate(idx.tolist()):
            if ix in wanted:
                yield ix, {nm: float(v[k]) for nm, v in chunk.items()}


def _collect(cols: Sequence[Column], model: SweepModel, require: Require, failures: _Failures) -> None:
    bad = np.flatnonzero(_shortfalls(cols, require))
    if not bad.size:
        return
    failures.count += int(bad.size)
    room = SHOWN_FAILURES - len(failures.shown)
    if room <= 0:
        return
    by = {c.name: c for c in cols}
    swept = column_names(model)[1 : 1 + len(model.names)]
    verdicts, reasons = by["verdict"].texts(), by["reason"].texts()
    for k in bad[:room].tolist():
        f = by["feasible"].values[k]
        failures.shown.append(
            Failure(
                index=int(by["index"].values[k]),
                values=tuple((nm, float(by[col].values[k])) for nm, col in zip(model.names, swept, strict=True)),
                verdict=str(verdicts[k]),
                reason=str(reasons[k]),
                feasible=None if f < 0 else bool(f),
            )
        )


def render_outcome(outcome: SweepOutcome, shard: tuple[int, int]) -> str:
    """The summary printed on stderr after a sweep."""
    where = f" (shard {shard[0]}/{shard[1]}: {outcome.evaluated} of {outcome.total})" if shard[1] > 1 else ""
    text = f"{outcome.system}{where}: {summary_line(outcome.summary)}"
    if outcome.spot_points:
        text += f"\nspot checks with sympy at points {', '.join(map(str, outcome.spot_points))}"
    if outcome.output is not None:
        text += f"\nwrote {outcome.output}"
    return text
