"""Preparing a sweep: the symbolic work done once, compiled to numpy.

This module owns :class:`SweepModel` and :func:`prepare`: which names are swept,
the gains given per point, the plan of the model checks (once, per point or at
spot points) and the condition (8) matrices compiled by ``lambdify``.  The
evaluation of chunks is :mod:`idapbc_cli.sweeps.evaluate`; the orchestration of a
whole sweep is :mod:`idapbc_cli.sweeps.run`.

Preparation (once per sweep)
    The swept parameters are set to ``null`` (``build_system(spec, overrides)``),
    so they stay free symbols, also through the parameters that depend on them.
    :func:`~idapbc_cli.analysis.condition.condition_matrices` gives alpha, beta, J, M,
    M_d, G, G_perp and Jg at q_d as expressions of the swept symbols, compiled
    once by ``lambdify(..., cse=True)`` (through
    :func:`~idapbc_cli.model.expr.numeric_function`) into one numpy function evaluated
    on whole chunks of points.  Gains enter no expression: alpha is per unit gain.
    The list of model checks comes from :func:`~idapbc_cli.analysis.model_checks.run_checks` at
    the first point (numbers, seeded sampling: the same in every shard), not on
    the free-symbol system, whose ``simplify`` runs under a time budget and may
    decide differently from one process to the next.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from fractions import Fraction
from typing import Any

import numpy as np
import sympy as sp

from ..analysis.model_checks import CheckStatus, run_checks
from ..analysis.performance import Thresholds, plant_stiffness
from ..base.deadline import step
from ..base.errors import IdapbcError, UsageError
from ..base.naming import CLI, Naming
from ..model.expr import numeric_function
from ..model.spec import SystemSpec
from ..model.system import System, build_system, with_annihilator

__all__ = ["DEFAULT_CHUNK", "CheckPlan", "CorrectionMode", "Kind", "SweepModel", "is_kv_name", "prepare", "spot_statuses"]

#: Points evaluated together; memory is bounded by this, not by the number of points.
DEFAULT_CHUNK = 65536

FloatArray = np.ndarray


# ---------------------------------------------------------------------------
# Preparation: symbolic once, compiled to numpy
# ---------------------------------------------------------------------------

#: Checks whose outcome never depends on the numbers (decided once for the sweep).
STRUCTURAL_CHECKS = ("dimensions", "symmetry")


class Kind(StrEnum):
    """How one model check is decided in a sweep."""

    CONST = "once"  # decided by the symbolic run for every point
    VECTOR = "per-point"  # vectorized numpy test per point
    SPOT = "spot"  # sympy at the spot points only


class CorrectionMode(StrEnum):
    """Which exactness correction a sweep applies (docs/method.md, "The exactness correction")."""

    MIN_NORM = "min-norm"  # the minimum-norm C per point (batched least-norm solve)
    GIVEN = "given"  # the file's explicit C (compiled: it may depend on swept parameters)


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
    correction: CorrectionMode | None = None
    _fn: Callable[..., Any] | None = None
    _layout: list[tuple[str, int, int]] = field(default_factory=list)
    _const: FloatArray | None = None
    _syms: tuple[sp.Symbol, ...] = ()
    #: Of the ``slow-decay`` and ``low-damping`` warnings (``--slow-decay-factor``, ``--min-damping``).
    thresholds: Thresholds = field(default_factory=Thresholds)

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
    def corrected(self) -> bool:
        """The law is ``u_C = u - C (q - q_d)`` (``--correct`` or the file's ``correction:``)."""
        return self.correction is not None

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
    system: System | None = None,
    correct: bool = False,
    kv: Any = None,
    thresholds: Thresholds | None = None,
    naming: Naming = CLI,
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
    system
        The system already built from ``spec`` (or by ``System.from_sympy``); only
        when no parameter is swept (swept parameters rebuild it from ``spec``).
    correct
        ``--correct``: judge the corrected law with the minimum-norm C at each point
        when the file has no ``correction:`` key (the key applies without it, as
        in ``simulate`` and ``controller``; an explicit C of the file wins).
    kv
        A fixed damping gain instead of the file's (``kv=`` of the API;
        :func:`idapbc_cli.model.gains.damping_matrix`).  A swept name ``Kv``
        (Kv = x I) or ``Kv[i,j]`` (the entries (i, j) and (j, i)) sweeps it instead;
        Kv enters only the linearized closed loop (``linearize``) and the model
        check ``Kv_pd``, decided per point.
    thresholds
        Of the ``slow-decay`` and ``low-damping`` warnings (defaults when None).
    naming
        How messages name the arguments: the CLI's options (``--grid``, ``--set``) or
        the API's keywords (``grid``, ``set``; :mod:`idapbc_cli.base.naming`).

    Raises
    ------
    UsageError
        For an unknown or doubly given name, or a ``null`` parameter not swept.
    SpecError
        When the file does not build.
    """
    step("sweep: model")
    set_ = dict(set_ or {})
    fixed_gains = dict(gains or {})
    params = [nm for nm, _, _ in spec.parameters]
    gain_names = (
        list(system.gain_names) if system is not None else list(dict.fromkeys(inv.gain for inv in spec.invariants))
    )
    seen: set[str] = set()
    kv_names = tuple(nm for nm in names if _KV_NAME.match(nm))
    grid = naming("grid")
    for nm in names:
        if nm in seen:
            raise UsageError(f"{grid} {nm}: '{nm}' is swept twice")
        seen.add(nm)
        if nm in kv_names:
            continue
        if nm not in params and nm not in gain_names:
            raise UsageError(
                f"{grid} {nm}: unknown name '{nm}' (parameters: {', '.join(params) or '-'};"
                f" gains: {', '.join(gain_names) or '-'})"
            )
        if nm in set_:
            raise UsageError(f"{grid} {nm}: '{nm}' is both swept and fixed by {naming('set')}")
        if nm in fixed_gains:
            raise UsageError(f"{grid} {nm}: '{nm}' is both swept and fixed by {naming('gains')}")
    swept_params = tuple(nm for nm in names if nm in params)
    swept_gains = tuple(nm for nm in names if nm in gain_names)
    overrides = dict(set_)
    overrides.update({nm: "null" for nm in swept_params})
    if system is not None and swept_params:
        raise UsageError(
            f"parameters {', '.join(swept_params)} can only be swept on a system read from a file"
        )
    system = with_annihilator(system if system is not None else build_system(spec, overrides, label=naming("set")))
    syms = tuple(s for s in system.params if str(s) in swept_params)
    symset = set(syms)
    extra = [str(s) for s in system.free if s not in symset]
    if extra:
        raise UsageError(
            f"parameter(s) {', '.join(extra)} of {spec.path} are null: sweep them ({grid}) or"
            f" give values ({naming('set')} NAME=VALUE)"
        )

    if kv is not None:
        from ..model.gains import with_damping

        system = with_damping(system, kv, "kv=")
    kv_syms, kv_matrix = _swept_damping(system, kv_names, linearize, naming)

    # -- gains given per point: file, --gain, swept -------------------------------
    from ..model.gains import resolve_gains

    gain_exprs = resolve_gains(system, fixed_gains, label=naming("gains"), swept=swept_gains) or {}
    given_names = set(gain_exprs) | set(swept_gains)

    # -- the check plan -------------------------------------------------------------
    plans, inputs, template = _plan_checks(system, syms, spec, overrides, first_point)
    if kv_matrix is not None:
        # The swept Kv must be positive definite at every point: Kv_pd is decided per point.
        inputs["Kv_sym"] = (kv_matrix + kv_matrix.T) / 2
        if not any(p.id == "Kv_pd" for p in plans):
            plans.append(CheckPlan("Kv_pd", 0, Kind.VECTOR, CheckStatus.PASS, ""))
        plans = [replace(p, kind=Kind.VECTOR) if p.id == "Kv_pd" else p for p in plans]
    all_fail = next((f"{p.id}" for p in plans if p.kind is Kind.CONST and p.status is CheckStatus.FAIL), None)

    # -- compiled blocks --------------------------------------------------------------
    blocks: dict[str, sp.Matrix] = dict(inputs)
    single: dict[str, bool] = {}
    spec_c = system.correction_spec
    correction = (
        CorrectionMode.GIVEN if isinstance(spec_c, sp.MatrixBase)
        else CorrectionMode.MIN_NORM if spec_c is not None or correct
        else None
    )
    if all_fail is None:
        from ..analysis.condition import condition_matrices

        cm = condition_matrices(system)
        for g in cm.gains:
            blocks[f"alpha:{g}"] = cm.alpha[g]
            single[g] = sum(inv.gain == g for inv in system.invariants) == 1
        blocks["beta"] = cm.beta
        blocks["skew"] = cm.skew
        blocks["J"] = cm.J
        if isinstance(spec_c, sp.MatrixBase):
            n_, m_ = int(cm.G.shape[0]), int(cm.G.shape[1])
            if tuple(spec_c.shape) != (m_, n_):
                from ..base.errors import Problem, SpecError

                raise SpecError([Problem(
                    f"correction: C must be {m_} x {n_} (one row per input, one column per coordinate),"
                    f" got {spec_c.shape[0]} x {spec_c.shape[1]}", system.spec.correction_pos,
                )])
            blocks["C"] = sp.Matrix(spec_c).xreplace(system.param_values)
        if linearize or correction is not None:
            blocks["M"] = cm.M
            blocks["Md"] = cm.Md
            blocks["G"] = cm.G
            blocks["Gp"] = cm.G_perp
            blocks["Jg"] = cm.Jg
        if linearize:
            blocks["Kv"] = system.kv_at_qd() if kv_matrix is None else kv_matrix
            blocks["P"] = plant_stiffness(system)  # the open loop's stiffness: time scale and K
            if cm.J2 is not None:
                blocks["J2"] = cm.J2  # J2(q_d, p = 0) enters A_cl (docs/method.md, "Linearized closed loop")
    for g, e in gain_exprs.items():
        blocks[f"gain:{g}"] = sp.Matrix([[e]])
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
        depends={k: _free_in(v, symset | set(kv_syms)) for k, v in blocks.items()},
        single_invariant=single,
        template=template,
        correction=correction,
        thresholds=thresholds or Thresholds(),
    )
    _compile(model, blocks, (*syms, *kv_syms))
    return model


#: A swept entry of the damping gain: ``Kv`` or ``Kv[i,j]`` (1-based).
_KV_NAME = re.compile(r"^Kv(?:\[([1-9][0-9]*),([1-9][0-9]*)\])?$")


def is_kv_name(name: str) -> bool:
    """True for a swept entry of the damping gain: ``Kv`` or ``Kv[i,j]``."""
    return _KV_NAME.match(name) is not None


def _swept_damping(
    system: System, names: Sequence[str], linearize: bool, naming: Naming = CLI
) -> tuple[tuple[sp.Symbol, ...], sp.Matrix | None]:
    """The symbols of the swept Kv entries and the Kv they make (None when Kv is not swept).

    ``Kv`` sweeps ``Kv = x I``; ``Kv[i,j]`` the entries (i, j) and (j, i) of the file's
    Kv (or I), so that Kv stays symmetric.
    """
    if not names:
        return (), None
    m = system.m
    grid = naming("grid")
    if not linearize:
        add = "--linearize (linearize=True)" if naming.cli else "linearize=True"
        raise UsageError(f"{grid} {names[0]}: Kv enters only the linearized closed loop: add {add}")
    syms = tuple(sp.Symbol(nm) for nm in names)
    if "Kv" in names:
        if len(names) > 1:
            raise UsageError(f"{grid} Kv: sweep either Kv (Kv = x I) or its entries Kv[i,j], not both ({', '.join(names)})")
        return syms, sp.eye(m) * syms[0]
    K = sp.Matrix(system.kv_at_qd())
    done: dict[tuple[int, int], str] = {}
    for nm, x in zip(names, syms, strict=True):
        mt = _KV_NAME.match(nm)
        assert mt is not None
        i, j = int(mt.group(1)), int(mt.group(2))
        if not (i <= m and j <= m):
            raise UsageError(f"{grid} {nm}: Kv is {m} x {m}, so i and j are 1..{m}")
        key = (min(i, j), max(i, j))
        if key in done:
            raise UsageError(f"{grid} {nm}: the same entry as {done[key]} (Kv is symmetric)")
        done[key] = nm
        K[i - 1, j - 1] = x
        K[j - 1, i - 1] = x
    return syms, K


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
        if c.id == "correction":
            # The file's correction: judged per point from the compiled blocks (sweep_eval).
            kind = Kind.VECTOR if syms else Kind.CONST
        elif vectorizable and any(_free_in(inputs[k], symset) for k in keys):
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
    model._fn = numeric_function(list(syms), flat, modules="numpy", cse=True)


def _to_float(e: sp.Expr) -> float:
    v = complex(sp.N(e, 30))
    return v.real if v.imag == 0 else math.nan


def spot_statuses(model: SweepModel, values: Mapping[str, float]) -> dict[tuple[str, int], CheckStatus]:
    """run_checks at one point (sympy, exact rationals of the floats); empty if it fails."""
    overrides = dict(model.fixed)
    overrides.update({nm: _exact_text(values[nm]) for nm in model.swept_params})
    try:
        return _statuses(run_checks(build_system(model.system.spec, overrides)))
    except Exception:  # noqa: BLE001 - also sympy internals: leave the point unchecked
        return {}
