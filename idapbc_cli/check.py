"""``idapbc check``: from a system file to a verdict, as data.

This module owns the orchestration of one check and its result type: model
checks, condition (8) matrices, feasibility (Finsler), the case and bound
(formula (15), the exact one-gain bound, or the LMI), the given gains, the
linearized closed loop and the overall verdict.  It renders nothing: see
:mod:`idapbc_cli.render`.

The verdict is never "pass" on condition (8) alone (unless ``theorem_only``):
when the skew part of J is not zero, eta is not a function and Theorem 1's
Lyapunov argument fails, so the linearization decides (MATH.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy as sp

from .checks import Check, CheckStatus, run_checks
from .classify import (
    Case,
    ExactBound,
    FinslerResult,
    TwoByTwo,
    classify_2x2,
    exact_bound,
    finsler,
    min_eig,
    per_gain_infimum,
)
from .condition import ConditionMatrices, condition_matrices
from .errors import IdapbcError, Position, UsageError
from .exact import REL_TOL, fmt_num, is_exact, positive_definite, sign_of, to_numpy, within
from .model import System, build_system
from .spec import Claim, load_spec

if TYPE_CHECKING:
    from .closed_loop import Linearization, ScanResult
    from .lmi import LmiResult

SCHEMA = "idapbc.check/1"


class Verdict(StrEnum):
    """Overall verdict of a check; maps to the exit code."""

    PASS = "pass"
    FAIL = "fail"
    INCONCLUSIVE = "inconclusive"

    @property
    def exit_code(self) -> int:
        """0 pass, 1 fail, 3 inconclusive."""
        return {"pass": 0, "fail": 1, "inconclusive": 3}[self.value]


class Method(StrEnum):
    """How the gain bounds were obtained."""

    FORMULA_15 = "formula-15"
    EXACT = "exact"
    LMI = "lmi"
    NONE = "none"


@dataclass(frozen=True)
class Warning_:
    """A warning with a stable code, e.g. ``eta-not-exact``."""

    code: str
    message: str

    def as_dict(self) -> dict[str, str]:
        """JSON form ``{code, message}``."""
        return {"code": self.code, "message": self.message}


@dataclass(frozen=True)
class GainBound:
    """Admissible interval of one gain: ``lower < k < upper`` (``upper`` None: no limit)."""

    lower: float | None
    upper: float | None
    strict: bool
    exact: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON form ``{lower, upper, strict, exact}``."""
        return {"lower": self.lower, "upper": self.upper, "strict": self.strict, "exact": self.exact}

    def describe(self, name: str) -> str:
        """``k > 2444.46`` style text."""
        if self.lower is None:
            return f"no admissible {name}"
        rel = ">" if self.strict else ">="
        return f"{name} {rel} {_g(self.lower)}"


def _g(x: float, digits: int = 6) -> str:
    return f"{x:.{digits}g}"


@dataclass(frozen=True)
class Classical:
    """The classical IDA-PBC route with a particular solution Vdn of (5).

    ``V_d = Vdn + V_dh``: q_d needs ``grad Vdn(q_d) = 0`` and the condition is
    ``Hess(Vdn)(q_d) + sum_i k_i alpha_i > 0``, the counterpart of (8) with
    ``Hess(Vdn)`` in place of beta.
    """

    gradient: tuple[float, ...]
    gradient_zero: bool
    hessian: sp.Matrix
    feasible: bool | None
    bounds: dict[str, GainBound]
    detail: str

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "gradient": list(self.gradient),
            "gradient_zero": self.gradient_zero,
            "hessian": [[float(sp.N(e, 30)) for e in self.hessian.row(i)] for i in range(self.hessian.shape[0])],
            "feasible": self.feasible,
            "bounds": {g: b.as_dict() for g, b in self.bounds.items()},
            "detail": self.detail,
        }


def classical_route(system: System, cm: ConditionMatrices) -> Classical | None:
    """Condition of the classical route when the file gives ``Vdn`` (None otherwise)."""
    if system.Vdn is None or cm.symbolic:
        return None
    grad = sp.Matrix([sp.diff(system.Vdn, x) for x in system.q])
    hess = sp.Matrix(system.ground(sp.hessian(system.Vdn, list(system.q)))).applyfunc(sp.nsimplify)
    gvals = [_num(v) for v in system.ground(grad)]
    scale = max([1.0] + [abs(_num(e)) for e in hess])
    gzero = all(sign_of(v, scale) == 0 for v in system.ground(grad))
    alphas = [cm.alpha[g] for g in cm.gains]
    bounds: dict[str, GainBound] = {}
    fin = finsler(alphas, hess)
    if fin.feasible:
        for name, inf in zip(cm.gains, per_gain_infimum(alphas, hess), strict=True):
            if inf.feasible and inf.bound is not None:
                val = _num(inf.bound) if isinstance(inf.bound, sp.Basic) else float(inf.bound)
                bounds[name] = GainBound(max(val, 0.0), None, True, _exact_text(inf.bound) if val > 0 else "0")
    if not gzero:
        detail = f"grad Vdn(q_d) = ({', '.join(_g(v, 4) for v in gvals)}) is not zero: q_d is not a critical point of Vdn + V_dh"
        feasible: bool | None = False
    elif fin.feasible:
        detail = "Hess(Vdn + V_dh)(q_d) > 0 for " + "; ".join(b.describe(k) for k, b in bounds.items())
        feasible = True
    else:
        detail = "no gain makes Hess(Vdn + V_dh)(q_d) > 0: " + fin.detail
        feasible = fin.feasible
    return Classical(tuple(gvals), gzero, hess, feasible, bounds, detail)


@dataclass(frozen=True)
class CheckOptions:
    """What a user can ask of ``check`` beyond the file."""

    set: Mapping[str, str] = field(default_factory=dict)
    gains: Mapping[str, str] = field(default_factory=dict)
    force_lmi: bool = False
    objective: str = "min-gain"
    k_max: float | None = None
    theorem_only: bool = False
    scan: bool = False
    scan_range: tuple[float, float] | None = None
    linearize: bool = True


@dataclass(frozen=True)
class CheckResult:
    """Everything ``idapbc check`` found for one file."""

    path: str
    system: str
    n: int
    m: int
    checks: tuple[Check, ...]
    gains: tuple[str, ...]
    matrices: ConditionMatrices | None
    finsler: FinslerResult | None
    two_by_two: TwoByTwo | None
    exact: ExactBound | None
    method: Method
    bounds: dict[str, GainBound]
    feasible: bool | None
    given_gains: dict[str, float] | None
    given_min_eig: float | None
    given_ok: bool | None
    lmi: LmiResult | None
    linearization: Linearization | None
    scan: ScanResult | None
    warnings: tuple[Warning_, ...]
    verdict: Verdict
    reason: str
    eta_skew_norm: float | None
    symbolic: bool = False
    classical: Classical | None = None
    spec_claim: Claim | None = None

    @property
    def exit_code(self) -> int:
        """0 pass, 1 fail, 3 inconclusive."""
        return self.verdict.exit_code

    @property
    def claim(self) -> Claim | None:
        """What the file's source claims for this design (the ``claim`` key)."""
        return self.spec_claim

    @property
    def case(self) -> str | None:
        """The paper's case (A1, A2, A3, PD or infeasible), when one gain and n = 2."""
        if self.two_by_two is None or not self.two_by_two.cases:
            return None
        return self.two_by_two.cases[0].value

    @property
    def cases(self) -> list[str]:
        """Every case of (14) that holds."""
        return [c.value for c in self.two_by_two.cases] if self.two_by_two else []

    @property
    def rho(self) -> float | None:
        """rho of (15) as a float, when numeric."""
        if self.two_by_two is None or self.two_by_two.rho.free_symbols:
            return None
        return float(sp.N(self.two_by_two.rho, 20))


def _num(e: sp.Expr) -> float:
    return float(sp.N(e, 30))


def _exact_text(e: sp.Expr | float | None) -> str | None:
    if isinstance(e, sp.Basic) and is_exact(e):
        return str(e)
    if isinstance(e, sp.Basic) and e.is_number:
        return str(e)
    return None


def parse_gain_args(items: list[str], what: str = "--gain") -> dict[str, str]:
    """Parse ``NAME=VALUE`` command-line pairs (values are expression text)."""
    out: dict[str, str] = {}
    for item in items:
        if "=" not in item:
            raise UsageError(f"{what} {item!r}: expected NAME=VALUE")
        k, v = item.split("=", 1)
        k, v = k.strip(), v.strip()
        if not k or not v:
            raise UsageError(f"{what} {item!r}: expected NAME=VALUE")
        out[k] = v
    return out


def load_system(path: str | Path, overrides: Mapping[str, str] | None = None) -> System:
    """Read and build a system file (raises :class:`~idapbc_cli.errors.SpecError`)."""
    return build_system(load_spec(path, partial=True), overrides or {})


def _given_gains(system: System, cli: Mapping[str, str]) -> dict[str, sp.Expr] | None:
    from . import expr as expr_mod

    gains: dict[str, sp.Expr] = dict(system.gains or {})
    names = {str(s): s for s in system.params}
    for k, text in cli.items():
        if k not in system.gain_names:
            raise UsageError(
                f"--gain {k}: unknown gain '{k}' (gains of {system.name}: {', '.join(system.gain_names)})"
            )
        gains[k] = expr_mod.parse_expression(text, names, exact_decimals=True)
    if not gains:
        return None
    grounded = {k: v.xreplace(system.param_values) for k, v in gains.items()}
    from .model import MAX_GAIN

    for k, val in grounded.items():
        if k not in cli:
            continue  # the file's gains are checked, and located, when the file is read
        if not val.free_symbols and sign_of(val) != 1:
            raise UsageError(f"--gain {k}={cli[k]}: the gains k_i of V_dh (7) must be positive")
        if not val.free_symbols and not abs(val) <= MAX_GAIN:
            raise UsageError(f"--gain {k}={cli[k]}: out of range (the limit is {MAX_GAIN:.0e})")
    missing = [g for g in system.gain_names if g not in gains]
    if missing:
        raise UsageError(
            f"gains given for {', '.join(sorted(gains))} but not for {', '.join(missing)};"
            " give every gain or none"
        )
    return grounded


def _fail_early(system: System, checks: list[Check], reason: str, verdict: Verdict) -> CheckResult:
    return CheckResult(
        path=system.spec.path,
        system=system.name,
        n=system.n,
        m=system.m,
        checks=tuple(checks),
        gains=system.gain_names,
        matrices=None,
        finsler=None,
        two_by_two=None,
        exact=None,
        method=Method.NONE,
        bounds={},
        feasible=None,
        given_gains=None,
        given_min_eig=None,
        given_ok=None,
        lmi=None,
        linearization=None,
        scan=None,
        warnings=(),
        verdict=verdict,
        reason=reason,
        eta_skew_norm=None,
    )




def run_check(path: str | Path, options: CheckOptions | None = None) -> CheckResult:
    """Check one system file end to end.

    Parameters
    ----------
    path
        The system file.
    options
        Command-line choices (``--set``, ``--gain``, ``--lmi``, ...).

    Returns
    -------
    CheckResult
        With a verdict; an unfavourable result is data, not an exception.

    Raises
    ------
    IdapbcError
        For invalid input (exit code 2).
    """
    opts = options or CheckOptions()
    system = load_system(path, opts.set)
    return check_system(system, opts)


def check_system(system: System, opts: CheckOptions) -> CheckResult:
    """Check a built system; see :func:`run_check`."""
    checks = run_checks(system)
    failed = [c for c in checks if c.status is CheckStatus.FAIL]
    warnings: list[Warning_] = [
        Warning_("kinetic-pde", c.detail) for c in checks if c.id == "kinetic_pde" and c.status is CheckStatus.WARN
    ]
    if failed:
        c = failed[0]
        return _fail_early(system, checks, f"model check '{c.id}' failed: {c.detail}", Verdict.FAIL)
    given = _given_gains(system, opts.gains)
    cm = condition_matrices(system)
    symbolic = cm.symbolic
    alphas = [cm.alpha[g] for g in cm.gains]

    # -- eta exactness -------------------------------------------------------
    skew_norm: float | None = None
    skew_nonzero: bool | None
    if symbolic:
        skew_nonzero = _nonzero_function(list(cm.skew))
    else:
        skew_norm = _num(cm.skew_norm())
        jscale = max([abs(_num(e)) for e in cm.J] + [1e-300])
        skew_nonzero = (
            any(e != 0 for e in cm.skew) if all(is_exact(e) for e in cm.skew) else skew_norm > REL_TOL * jscale
        )
    if skew_nonzero:
        warnings.append(
            Warning_(
                "eta-not-exact",
                f"the Jacobian J of grad eta is not symmetric at q_d (|S| = {_g(skew_norm or float('nan'), 4)}):"
                " eta is not a function, so Theorem 1's proof does not apply and condition (8)"
                " is not sufficient; the linearization decides",
            )
        )

    # -- feasibility and bounds ----------------------------------------------
    undecided_fin = FinslerResult(None, 0, (), "beta on the null space of the alpha_i depends on free parameters")
    fin = within(0.5, lambda: finsler(alphas, cm.beta), undecided_fin) if symbolic else finsler(alphas, cm.beta)
    tbt: TwoByTwo | None = None
    ex: ExactBound | None = None
    lmi_res: LmiResult | None = None
    bounds: dict[str, GainBound] = {}
    method = Method.NONE
    feasible = fin.feasible
    one_gain = len(cm.gains) == 1
    if one_gain:
        g = cm.gains[0]
        alpha = cm.alpha[g]
        undecided_ex = ExactBound(None, None, "undecided with free parameters")
        ex = within(0.5, lambda: exact_bound(alpha, cm.beta), undecided_ex) if symbolic else exact_bound(alpha, cm.beta)
        method = Method.EXACT
        if system.n == 2:
            tbt = classify_2x2(alpha, cm.beta)
            method = Method.FORMULA_15
            _cross_check(tbt, ex, fin)
            ascale = max([abs(_num(e)) for e in alpha if not e.free_symbols] + [1e-300])
            if sign_of(alpha[0, 0], ascale) == 0 or sign_of(alpha[1, 1], ascale) == 0:
                warnings.append(
                    Warning_(
                        "alpha-diagonal-zero",
                        "alpha_1 or alpha_3 is zero: the paper's (15) divides by it; that term"
                        " is dropped and the matching diagonal entry of beta must be positive",
                    )
                )
        if ex.feasible and ex.bound is not None and not symbolic:
            kstar = _num(ex.bound) if isinstance(ex.bound, sp.Basic) else float(ex.bound)
            lower = max(kstar, 0.0)
            exact_txt = _exact_text(ex.bound) if kstar > 0 else "0"
            bounds[g] = GainBound(lower, None, True, exact_txt)
        elif ex.feasible is False:
            bounds[g] = GainBound(None, None, True, None)
    if not symbolic and fin.feasible is not None and (not one_gain or opts.force_lmi):
        lmi_res = _solve_lmi(alphas, cm.beta, opts)
        method = Method.LMI
        from .lmi import LmiOutcome

        if lmi_res.outcome is LmiOutcome.FEASIBLE and not fin.feasible:
            raise IdapbcError(
                "internal error: the LMI returned verified gains although Finsler's test says"
                f" no gain exists ({fin.detail}); please report this"
            )
        if lmi_res.outcome is LmiOutcome.INFEASIBLE and fin.feasible:
            warnings.append(
                Warning_(
                    "lmi-margin",
                    "Finsler's test says gains exist, but none reaches the LMI margin"
                    f" eps = {_g(lmi_res.margin, 3)}: the admissible gains are very large or"
                    " (8) barely holds",
                )
            )
        if lmi_res.outcome is LmiOutcome.FEASIBLE and not one_gain:
            # Exact per-gain infima (restricted one-gain bounds), not the eps-shifted SDP ones.
            for name, inf in zip(cm.gains, per_gain_infimum(alphas, cm.beta), strict=True):
                if inf.feasible and inf.bound is not None:
                    val = _num(inf.bound) if isinstance(inf.bound, sp.Basic) else float(inf.bound)
                    lower = max(val, 0.0)
                    bounds[name] = GainBound(lower, None, True, _exact_text(inf.bound) if lower > 0 else "0")
        elif lmi_res.outcome is LmiOutcome.FEASIBLE and lmi_res.gains is not None:
            if opts.objective == "min-gain":
                bounds[cm.gains[0]] = GainBound(float(lmi_res.gains[0]), None, True, None)
        elif lmi_res.outcome is LmiOutcome.INFEASIBLE:
            feasible = False
        elif fin.feasible:
            feasible = None
    if not symbolic and fin.feasible is False:
        feasible = False
        for name in cm.gains:
            bounds.setdefault(name, GainBound(None, None, True, None))

    # -- given gains -----------------------------------------------------------
    given_f: dict[str, float] | None = None
    given_min: float | None = None
    given_ok: bool | None = None
    if given is not None:
        C = cm.condition_matrix(given)
        if not any(e.free_symbols for e in C):
            given_f = {k: _num(v) for k, v in given.items()}
            given_min = min_eig(C)
            given_ok = positive_definite(C)

    lin: Linearization | None = None
    scan: ScanResult | None = None

    def done(verdict: Verdict, reason: str, *, symbolic: bool = False) -> CheckResult:
        # No pass while a model check is undecided (validate exits 3 there too).
        open_checks = [c for c in checks if c.status is CheckStatus.UNDECIDED]
        if verdict is Verdict.PASS and open_checks:
            c = open_checks[0]
            verdict = Verdict.INCONCLUSIVE
            reason = f"model check '{c.id}' is undecided: {c.detail}; otherwise {reason}"
        return CheckResult(
            path=system.spec.path, system=system.name, n=system.n, m=system.m,
            checks=tuple(checks), gains=cm.gains, matrices=cm, finsler=fin,
            two_by_two=tbt, exact=ex, method=method, bounds=bounds, feasible=feasible,
            given_gains=given_f, given_min_eig=given_min, given_ok=given_ok, lmi=lmi_res,
            linearization=lin, scan=scan, warnings=tuple(warnings), verdict=verdict,
            reason=reason, eta_skew_norm=skew_norm, symbolic=symbolic,
            classical=classical_route(system, cm), spec_claim=system.spec.claim,
        )

    # -- symbolic mode ---------------------------------------------------------
    if symbolic:
        undecided = feasible is None or (tbt is not None and not tbt.decided)
        reason = (
            "free parameters keep the signs undecided: see the symbolic alpha and beta"
            if undecided
            else (
                "condition (8) can be satisfied for the free parameters as given"
                if feasible
                else "no gain can satisfy (8) for these parameters: change M_d"
            )
        )
        verdict = Verdict.INCONCLUSIVE if undecided or feasible else Verdict.FAIL
        return done(verdict, reason, symbolic=True)

    # -- verdict on (8) --------------------------------------------------------
    if feasible is False:
        if fin.feasible is False:
            reason = f"no gain can satisfy (8): {fin.detail}; change M_d"
        else:
            reason = "no gain can satisfy (8): " + (lmi_res.reason if lmi_res else "rho <= 0")
        if lmi_res is not None and fin.feasible is False:
            reason += f" (the LMI agrees: {lmi_res.outcome.value}, {lmi_res.solver} status {lmi_res.status})"
        return done(Verdict.FAIL, reason)
    if feasible is None and given_ok:
        feasible = True  # the given gains satisfy (8): that settles feasibility
    if feasible is None and given_ok is not False:
        reason = "the LMI solver gave no verified answer: " + (lmi_res.reason if lmi_res else "")
        return done(Verdict.INCONCLUSIVE, reason)
    cond_text = "; ".join(b.describe(k) for k, b in bounds.items()) or "some gains"
    if given_ok is False:
        reason = (
            f"the given gains {_gains_text(given_f)} violate (8): min eig of"
            f" sum k_i alpha_i + beta = {_g(given_min or 0.0, 4)} (admissible: {cond_text})"
        )
        return done(Verdict.FAIL, reason)

    # -- the linearized closed loop decides --------------------------------------
    probe = given_f if given_f is not None else _probe(cm.gains, bounds, lmi_res)
    if opts.linearize and not opts.theorem_only:
        lin = _linearize(system, cm, probe)
    if opts.scan and one_gain:
        scan = _scan(system, cm, bounds, opts)
    verdict, reason = _verdict(cond_text, probe, given_f is not None, lin, bool(skew_nonzero), opts.theorem_only)
    return done(verdict, reason)


def _nonzero_function(entries: list[sp.Expr]) -> bool | None:
    """Whether some entry is not identically zero as a function of the free parameters.

    A nonzero value at a seeded random point proves it; all zeros at three points
    are confirmed by expansion within a time budget (None when that runs out).
    """
    import random

    from .exact import time_budget

    syms = sorted({x for e in entries for x in e.free_symbols}, key=str)
    rng = random.Random(7)
    for _ in range(3):
        point = {x: sp.Rational(rng.randint(101, 199), 100) for x in syms}
        for e in entries:
            try:
                v = complex(sp.N(e.xreplace(point), 30))
            except (TypeError, ValueError, ZeroDivisionError):
                continue
            if abs(v) > 1e-20:
                return True
    with time_budget(1.0) as enforced:
        if not enforced:
            return None
        try:
            return not all(sp.expand(e) == 0 for e in entries) and None
        except TimeoutError:
            return None


def _gains_text(g: Mapping[str, float] | None) -> str:
    return ", ".join(f"{k} = {_g(v)}" for k, v in (g or {}).items())


def _verdict(
    cond_text: str,
    probe: Mapping[str, float],
    given: bool,
    lin: Linearization | None,
    skew: bool,
    theorem_only: bool,
) -> tuple[Verdict, str]:
    at = _gains_text(probe)
    where = "at the given gains" if given else f"at the probe {at}"
    if lin is None and not theorem_only and skew:
        return Verdict.INCONCLUSIVE, (
            f"condition (8) holds for {cond_text}, but eta is not exact and the linearization"
            " was not run, so nothing decides stability"
        )
    if theorem_only or lin is None:
        note = " (judged by condition (8) alone, as the paper does)" if theorem_only else ""
        if given:
            return Verdict.PASS, f"the given gains {at} satisfy condition (8){note}"
        return Verdict.PASS, f"condition (8) holds for {cond_text}{note}"
    v = lin.verdict.value
    mre = _g(lin.max_real_part, 3)
    if v == "hurwitz":
        return Verdict.PASS, (
            f"condition (8) holds for {cond_text}, and the linearized closed loop {where}"
            f" is hurwitz (max Re = {mre})"
        )
    if v == "marginal":
        if not skew:
            return Verdict.PASS, (
                f"condition (8) holds for {cond_text} and eta is exact, so Theorem 1's Lyapunov"
                f" function H_d + eta exists; the linearization {where} is marginal"
                " (eigenvalues on the imaginary axis), so stability is not asymptotic"
            )
        return Verdict.INCONCLUSIVE, (
            f"condition (8) holds for {cond_text}, but the linearization {where} is marginal"
            " and eta is not exact, so neither Theorem 1 nor the linearization decides"
        )
    tail = (
        ": eta is not exact here, so Theorem 1 does not apply"
        if skew
        else " although eta is exact"
    )
    return Verdict.FAIL, (
        f"condition (8) holds for {cond_text}, but the closed loop is unstable {where}"
        f" (max Re = {mre}){tail}"
    )


def _probe(
    gains: tuple[str, ...], bounds: Mapping[str, GainBound], lmi_res: LmiResult | None
) -> dict[str, float]:
    """Twice the lower bound, or 1 where the bound is 0 (MATH.md / the issue's probe)."""
    if lmi_res is not None and lmi_res.gains is not None and len(gains) > 1:
        return {g: (2 * k if k > 1e-9 else 1.0) for g, k in zip(gains, lmi_res.gains, strict=True)}
    out = {}
    for g in gains:
        b = bounds.get(g)
        lo = b.lower if b is not None and b.lower is not None else 0.0
        out[g] = 2 * lo if lo > 0 else 1.0
    return out


def _kv(system: System) -> np.ndarray:
    if system.Kv is None:
        return np.eye(system.m)
    return to_numpy(sp.Matrix(system.ground(system.Kv)))


def _H(cm: ConditionMatrices, gains: Mapping[str, float]) -> np.ndarray:
    H = np.zeros(cm.beta.shape, dtype=float)
    for g in cm.gains:
        H = H + gains[g] * to_numpy(cm.alpha[g])
    return H


def _linearize(system: System, cm: ConditionMatrices, gains: Mapping[str, float]) -> Linearization:
    from .closed_loop import ClosedLoopError, assess, linearize

    Kv = _kv(system)
    try:
        A = linearize(to_numpy(cm.M), to_numpy(cm.Md), to_numpy(cm.G), to_numpy(cm.G_perp), to_numpy(cm.Jg), _H(cm, gains), Kv)
        return assess(A, gains, Kv)
    except ClosedLoopError as exc:  # caused by the file: point at the key it comes from
        raise ClosedLoopError(exc.message, _key_position(system, exc.matrix), exc.matrix) from None


def _key_position(system: System, matrix: str) -> Position:
    """Where the file defines ``matrix`` (its key; the top of the file when absent)."""
    keys = {
        "M": ["M"], "Md": ["Md", "Md_inv"], "G": ["G"], "G_perp": ["G_perp", "G"],
        "G_perp G_perp^T": ["G_perp", "G"], "Kv": ["Kv"], "Jg": ["V", "G_perp", "G"],
        "H": ["invariants", "gains"],
    }  # fmt: skip
    for key in keys.get(matrix.split(" ")[0] if matrix not in keys else matrix, []):
        if key in system.spec.key_pos:
            return system.spec.key_pos[key]
    return Position(system.spec.path, 1, 1)


def _scan(
    system: System, cm: ConditionMatrices, bounds: Mapping[str, GainBound], opts: CheckOptions
) -> ScanResult:
    from .closed_loop import linearize, scan_hurwitz

    g = cm.gains[0]
    Kv = _kv(system)
    M, Md, G, Gp, Jg = to_numpy(cm.M), to_numpy(cm.Md), to_numpy(cm.G), to_numpy(cm.G_perp), to_numpy(cm.Jg)
    a = to_numpy(cm.alpha[g])
    if opts.scan_range is not None:
        lo, hi = opts.scan_range
    else:
        b = bounds.get(g)
        base = b.lower if b is not None and b.lower else 1.0
        lo, hi = base / 100, base * 1e4
    from .closed_loop import ClosedLoopError

    try:
        return scan_hurwitz(lambda k: linearize(M, Md, G, Gp, Jg, k * a, Kv), lo, hi, gain=g, Kv=Kv)
    except ClosedLoopError as exc:  # caused by the file: point at the key it comes from
        raise ClosedLoopError(exc.message, _key_position(system, exc.matrix), exc.matrix) from None


def _solve_lmi(alphas: list[sp.Matrix], beta: sp.Matrix, opts: CheckOptions) -> LmiResult:
    from .lmi import Objective, solve_lmi

    objective = {
        "min-gain": Objective.MIN_GAIN,
        "max-margin": Objective.MAX_MARGIN,
        "feasible": Objective.FEASIBLE,
    }[opts.objective]
    if objective is Objective.MAX_MARGIN and opts.k_max is None:
        raise UsageError("--objective max-margin needs --k-max (the bound on every gain)")
    # Per-gain infima come exactly from classify.per_gain_infimum, not from extra SDPs.
    return solve_lmi([to_numpy(a) for a in alphas], to_numpy(beta), objective, k_max=opts.k_max, with_infimum=False)


def _cross_check(tbt: TwoByTwo, ex: ExactBound, fin: FinslerResult) -> None:
    """(15), the exact bound and Finsler must agree; disagreement is a bug."""
    if not tbt.decided or ex.feasible is None:
        return
    if (tbt.bound15 is not None) != bool(ex.feasible) or bool(ex.feasible) != bool(fin.feasible):
        raise IdapbcError(
            f"internal error: formula (15) ({tbt.bound15}), the exact bound ({ex.bound}) and"
            f" Finsler's test ({fin.feasible}) disagree on feasibility; please report this"
        )
    if tbt.bound15 is not None and ex.bound is not None:
        b15 = max(_num(tbt.bound15), 0.0)
        bx = max(float(sp.N(ex.bound, 30)) if isinstance(ex.bound, sp.Basic) else float(ex.bound), 0.0)
        if not math.isclose(b15, bx, rel_tol=1e-9, abs_tol=1e-12 * max(1.0, abs(bx))):
            raise IdapbcError(
                f"internal error: formula (15) gives {b15!r} but the exact bound is {bx!r};"
                " please report this"
            )


__all__ = [
    "SCHEMA",
    "Case",
    "CheckOptions",
    "CheckResult",
    "GainBound",
    "Method",
    "Verdict",
    "Warning_",
    "check_system",
    "fmt_num",
    "load_system",
    "parse_gain_args",
    "run_check",
]
