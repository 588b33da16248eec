"""``idapbc check``: from a system file to a verdict, as data.

This module owns the orchestration of one check and its result type: model
checks, condition (8) matrices, feasibility (Finsler), the case and bound
(formula (15), the exact one-gain bound, or the LMI), the given gains, the
linearized closed loop and the overall verdict.  It renders nothing: see
:mod:`idapbc_cli.output.render` (``str(result)`` goes through
:mod:`idapbc_cli.base.present`).

The verdict is never "pass" on condition (8) alone (unless ``theorem_only``):
when the skew part of J is not zero, eta is not a function and Theorem 1's
Lyapunov argument fails, so the linearization decides (docs/method.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import sympy as sp

from ..base import present
from ..base.errors import IdapbcError, InternalError, Position, SpecError, UsageError
from ..base.exact import (
    MAX_SYMBOLIC_NODES,
    REL_TOL,
    is_exact,
    positive_definite,
    sign_of,
    to_numpy,
    within_size,
)
from ..base.fmt import fmt_num
from ..base.naming import CLI, Naming
from ..base.reprs import short_repr
from ..model.spec import Claim, load_spec
from ..model.system import System, build_system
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
from .domain import LawDomain
from .model_checks import Check, CheckStatus, run_checks
from .performance import Thresholds
from .robust import FRAGILE_THRESHOLD, Box, Robustness
from .verdict import LIN_CODES, REASONS, Reason
from .verdict import decide as decide_verdict

if TYPE_CHECKING:
    from .closed_loop import Linearization, ScanResult
    from .correction import CorrectionAnalysis
    from .lmi import LmiResult

SCHEMA = "idapbc.check/1"
#: Warnings on a hurwitz design that is not usable (docs/method.md, "Closed-loop figures").
USABILITY_WARNINGS = ("slow-decay", "low-damping")


class Verdict(StrEnum):
    """Overall verdict of a check (the command line maps it to its exit code: :func:`idapbc_cli.cli.exit_code`)."""

    PASS = "pass"
    FAIL = "fail"
    INCONCLUSIVE = "inconclusive"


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

    def __repr__(self) -> str:
        """``Warning_(code='eta-not-exact', message='...')``, at most 200 characters."""
        return short_repr("Warning_", [("code", self.code), ("message", self.message)])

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


_g = fmt_num  # six significant figures (exact.fmt_num on floats)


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

    def __repr__(self) -> str:
        """``Classical(feasible=True, bound='k > 0', detail='...')``, at most 200 characters."""
        bounds = "; ".join(b.describe(g) for g, b in self.bounds.items()) or None
        return short_repr("Classical", [
            ("feasible", self.feasible), ("gradient_zero", self.gradient_zero), ("bound", bounds), ("detail", self.detail),
        ])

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
    #: Gain name -> expression text (or an exact number, from the API and the correction).
    gains: Mapping[str, str | sp.Expr | float] = field(default_factory=dict)
    force_lmi: bool = False
    objective: str = "min-gain"
    k_max: float | None = None
    theorem_only: bool = False
    scan: bool = False
    scan_range: tuple[float, float] | None = None
    linearize: bool = True
    #: Where ``gains`` came from, for messages (the CLI: ``--gain``; the API: ``gains=``).
    gain_label: str = "--gain"
    #: Judge the corrected law u - C (q - q_d) (docs/method.md, "The exactness correction"):
    #: the minimum-norm C, or the file's ``correction:`` C.  A file with that key is
    #: corrected whatever this says.
    correct: bool = False
    #: The uncertainty box of ``--perturb`` / ``--actuator-gain`` (docs/method.md, "Robustness").
    box: Box | None = None
    #: Margins (actuator gain, each physical parameter) of a hurwitz linearization.
    margins: bool = True
    #: A margin below this relative error raises the ``fragile`` warning.
    fragile_threshold: float = FRAGILE_THRESHOLD
    #: The damping gain Kv instead of the file's (``--kv`` text, a number, a nested list,
    #: an array or a sympy matrix; :func:`idapbc_cli.gains.damping_matrix`); None: the file's.
    kv: Any = None
    #: Where ``kv`` came from, for messages (``--kv``, ``kv=``).
    kv_label: str = "--kv"
    #: Thresholds of the ``slow-decay`` and ``low-damping`` warnings (docs/method.md,
    #: "Closed-loop figures"); they never change the verdict.
    thresholds: Thresholds = field(default_factory=Thresholds)
    #: How messages name the other options: the CLI's (``--theorem-only``) or the API's
    #: keywords (``theorem_only``; :mod:`idapbc_cli.base.naming`).
    naming: Naming = CLI
    #: Find the law's domain (docs/method.md, "The law's domain"): the box around q_d in which it is defined.
    domain: bool = True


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
    reason_code: str
    eta_skew_norm: float | None
    symbolic: bool = False
    classical: Classical | None = None
    spec_claim: Claim | None = None
    theorem_only: bool = False
    #: The corrected design (``correct`` or a ``correction:`` key); its verdict is the result's.
    correction: CorrectionAnalysis | None = None
    #: Without a correction: the sentence saying what the corrected law achieves, on a fail
    #: caused by eta-not-exact when a C exists (it names no option: the CLI adds that).
    correction_hint: str | None = None
    #: When the correction decided the verdict: the paper's (uncorrected) design, judged alone.
    paper: CheckResult | None = None
    #: Margins and the sampled robust verdict of the judged design (docs/method.md, "Robustness");
    #: None without a linearization.
    robustness: Robustness | None = None
    #: The box around q_d in which the law is defined (docs/method.md, "The law's domain"); None
    #: with free parameters, with --theorem-only or when not asked for.  The corrected law has the same.
    domain: LawDomain | None = None

    @property
    def robust_passed(self) -> bool | None:
        """Every sampled point of the box is hurwitz (None without a box); sampling is not a proof."""
        if self.robustness is None or self.robustness.box is None:
            return None
        return self.robustness.box.passed

    @property
    def reason(self) -> str:
        """The sentence that explains the verdict (made from :attr:`reason_code`)."""
        from .reasons import reason_text

        return reason_text(self)

    @property
    def eta_exact(self) -> bool:
        """False when the skew part of J is not zero (the ``eta-not-exact`` warning)."""
        return not any(w.code == "eta-not-exact" for w in self.warnings)

    def __str__(self) -> str:
        return present.text(self)  # check's text report (idapbc_cli.output.render)

    def _repr_markdown_(self) -> str:
        return present.markdown(self)  # the report's markdown (idapbc_cli.output.report)

    def __repr__(self) -> str:
        """``CheckResult('pendubot', verdict=fail, reason='unstable', case=A1, bound='k > 2444.46', ...)``, at most 200 characters."""
        # When the correction decided the verdict, its figures are shown (paper=: the uncorrected verdict).
        judged = self.correction.result if self.paper is not None and self.correction is not None else None
        shown = judged if judged is not None else self
        lin = shown.linearization
        bounds = "; ".join(b.describe(g) for g, b in shown.bounds.items()) or None
        paper = None if self.paper is None else self.paper.verdict
        return short_repr("CheckResult", [
            ("verdict", self.verdict), ("reason", self.reason_code), ("paper", paper), ("case", shown.case),
            ("bound", bounds), ("max_re", None if lin is None else lin.max_real_part),
            ("gains", self.given_gains or None), ("path", self.path),
        ], lead=self.system)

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


def load_system(path: str | Path, overrides: Mapping[str, str] | None = None, *, label: str = "--set") -> System:
    """Read and build a system file (raises :class:`~idapbc_cli.base.errors.SpecError`);
    ``label`` names the overrides in messages (``--set``; ``ip.load``: ``set``)."""
    return build_system(load_spec(path, partial=True), overrides or {}, label=label)


def _given_gains(
    system: System, given: Mapping[str, str | sp.Expr | float], label: str = "--gain"
) -> dict[str, sp.Expr] | None:
    from ..model.gains import resolve_gains

    return resolve_gains(system, given, label=label)


def _fail_early(system: System, checks: list[Check], reason_code: str, verdict: Verdict) -> CheckResult:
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
        reason_code=reason_code,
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
    """Check a built system; see :func:`run_check`.

    The judged design (the corrected one when the correction decided the verdict)
    then gets its robustness figures (:func:`with_robustness`).

    The paper's design is judged first.  When ``opts.correct`` is set or the
    file has a ``correction:`` key, the corrected law u - C (q - q_d) is judged
    by the same pipeline (:func:`check_corrected`: condition (8) with beta_C,
    eta's exactness from J_C, A_cl with G C, the same options) and its verdict
    and reason code become the result's; where no C exists the paper's verdict
    stands.  Otherwise a fail caused by eta-not-exact carries the sentence of
    what the correction would give.
    """
    from ..model.gains import with_damping

    system = with_damping(system, opts.kv, opts.kv_label)
    return with_domain(system, with_robustness(system, _check_system(system, opts), opts), opts)


def with_domain(system: System, res: CheckResult, opts: CheckOptions) -> CheckResult:
    """``res`` with the law's domain (:func:`idapbc_cli.analysis.domain.law_domain`) when the law has numbers.

    Nothing is added with free parameters, with ``--theorem-only`` or without ``opts.domain``;
    a law whose terms cannot be evaluated (a SpecError of its blocks) gets none either.
    """
    if not opts.domain or opts.theorem_only or res.symbolic or res.matrices is None or system.free:
        return res
    from .domain import law_domain

    try:
        return replace(res, domain=law_domain(system))
    except SpecError:
        return res


def with_robustness(system: System, res: CheckResult, opts: CheckOptions) -> CheckResult:
    """``res`` with the margins and the box verdict of its judged design (docs/method.md, "Robustness").

    The judged design is the corrected one when the correction decided the verdict,
    else the paper's; its gains are those of its linearization (given or the probe).
    Nothing is added without a numeric linearization.  A margin below
    ``opts.fragile_threshold`` adds the ``fragile`` warning.
    """
    from ..base.deadline import step
    from .robust import robustness

    judged = res.correction.result if res.correction is not None and res.correction.result is not None else res
    lin = judged.linearization
    box = opts.box if opts.box is not None and not opts.box.empty else None
    if lin is None or judged.symbolic or judged.matrices is None or (not opts.margins and box is None):
        if box is None:
            return res
        if opts.theorem_only or not opts.linearize:
            n = opts.naming
            raise UsageError(
                f"{n('perturb')}/{n('actuator_gain')} judge the linearized closed loop: not with {n('theorem_only')}"
                + ("" if n.cli else " or linearize=False")
            )
        from .robust import box_texts

        why = "no linearized closed loop to perturb (no admissible gain, or free parameters)"
        return replace(res, robustness=Robustness(None, None, float("nan"), why, box_texts(box)))
    step("robustness")
    C = None if judged.matrices.C is None else to_numpy(judged.matrices.C)
    rob = robustness(
        system, lin.gains, _kv(system), C, box, threshold=opts.fragile_threshold,
        with_margins=opts.margins, nominal_hurwitz=lin.verdict.value == "hurwitz",
        nominal_max_re=lin.max_real_part,
    )  # fmt: skip
    warnings = res.warnings
    if rob.margins is not None and rob.margins.fragile:
        who = "the corrected design" if judged is not res else "the design"
        warnings = (*warnings, Warning_(
            "fragile",
            f"{who} is fragile: {', '.join(rob.margins.fragile)} destabilize its linearization"
            f" (a margin below {opts.fragile_threshold:.0%}; the plant is never the nominal model)",
        ))  # fmt: skip
    return replace(res, robustness=rob, warnings=warnings)


def _check_system(system: System, opts: CheckOptions) -> CheckResult:
    from .correction import CorrectionAnalysis, correction_for

    res = _check_paper_design(system, opts)
    _refuse_given_correction(system, res.checks)
    cm = res.matrices
    if cm is None or res.symbolic:
        if opts.correct and res.symbolic:
            free = ", ".join(map(str, system.free))
            raise UsageError(f"the exactness correction needs a value for every parameter (free: {free})")
        return res
    if opts.correct or system.correction_spec is not None:
        corr = correction_for(system, cm, force=opts.correct)
        if corr is None:
            return res
        if not corr.exists:  # no C exists for this M_d: the paper's verdict stands
            return replace(res, correction=CorrectionAnalysis(corr, None, corr.target))
        res_c = check_corrected(system, cm, corr, opts, checks=res.checks)
        # The corrected design is the one handed over: its usability warnings are the result's too.
        usability = tuple(
            Warning_(w.code, f"corrected law: {w.message}") for w in res_c.warnings if w.code in USABILITY_WARNINGS
        )
        return replace(
            res, correction=CorrectionAnalysis(corr, res_c, None), verdict=res_c.verdict,
            reason_code=res_c.reason_code, paper=res,
            warnings=tuple(w for w in res.warnings if w.code not in USABILITY_WARNINGS) + usability,
        )
    if res.verdict is Verdict.FAIL and not res.eta_exact:
        from .reasons import hint_text

        try:
            corr = correction_for(system, cm, force=True, with_target=False)
            if corr is None or not corr.exists:
                return res
            res_c = check_corrected(system, cm, corr, replace(opts, scan=False), checks=res.checks)
        except IdapbcError:
            return res
        return replace(res, correction_hint=hint_text(res_c))
    return res


def _refuse_given_correction(system: System, checks: tuple[Check, ...]) -> None:
    """An explicit ``correction:`` C that leaves J_C non-symmetric is an input error.

    docs/method.md, "The exactness correction"; docs/system-file.md: the error is located at
    the ``correction:`` value (exit 2), in check as in simulate and controller.
    The model check ``correction`` (what validate reports) found it; here the
    same :func:`idapbc_cli.analysis.correction.correction_for` raises it.
    """
    from .correction import correction_for

    if not isinstance(system.correction_spec, sp.MatrixBase):
        return
    if not any(c.id == "correction" and c.status is CheckStatus.FAIL for c in checks):
        return
    try:
        cm = condition_matrices(system)
    except IdapbcError:
        return  # the model check failed on the condition matrices themselves: its FAIL stands
    correction_for(system, cm)


def check_corrected(
    system: System,
    cm: ConditionMatrices,
    correction: Any,
    opts: CheckOptions,
    *,
    checks: tuple[Check, ...] | None = None,
) -> CheckResult:
    """The corrected law ``u - C (q - q_d)`` judged by check's one pipeline.

    docs/method.md, "The exactness correction": beta -> ``beta_C``, the skew part
    of ``J_C`` decides whether eta is exact, and A_cl has ``G C`` in its stiffness
    (:func:`idapbc_cli.analysis.condition.corrected`); everything else (Finsler, the bounds,
    the LMI, the given gains, the probe, the linearization, the scan, the verdict
    rule of :func:`idapbc_cli.analysis.verdict.decide`, the demotion of an undecided model
    check) is :func:`_check_paper_design`'s, with the same options, as in
    ``sweep --correct``.

    Parameters
    ----------
    system
        The system (numeric).
    cm
        Its condition matrices (the paper's law).
    correction
        A :class:`idapbc_cli.analysis.correction.Correction`; one that leaves J_C
        non-symmetric is judged as it is (eta not exact: the linearization decides).
    opts
        The options of the check.
    checks
        The model checks already run on ``system`` (not run again).
    """
    from .condition import corrected

    return _check_paper_design(system, opts, matrices=corrected(cm, correction), checks=checks)


def _check_paper_design(
    system: System,
    opts: CheckOptions,
    *,
    matrices: ConditionMatrices | None = None,
    checks: tuple[Check, ...] | None = None,
) -> CheckResult:
    """One design judged: the paper's (``matrices`` None), or the corrected one (see :func:`check_corrected`)."""
    return _judge_design(system, opts, matrices, list(checks) if checks is not None else run_checks(system))


def _judge_design(
    system: System, opts: CheckOptions, matrices: ConditionMatrices | None, checks: list[Check]
) -> CheckResult:
    failed = [c for c in checks if c.status is CheckStatus.FAIL]
    warnings: list[Warning_] = [
        Warning_("kinetic-pde", c.detail) for c in checks if c.id == "kinetic_pde" and c.status is CheckStatus.WARN
    ]
    if failed:
        return _fail_early(system, checks, Reason.MODEL.value, Verdict.FAIL)
    given = _given_gains(system, opts.gains, opts.gain_label)
    paper = matrices is None
    cm = condition_matrices(system) if matrices is None else matrices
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
                "the Jacobian J of grad eta is not symmetric at q_d ("
                + (f"|S| = {_g(skew_norm, 4)}" if skew_norm is not None else "S is not identically zero")
                + "):"
                " eta is not a function, so Theorem 1's proof does not apply and condition (8)"
                " is not sufficient; the linearization decides",
            )
        )

    # -- feasibility and bounds ----------------------------------------------
    undecided_fin = FinslerResult(None, 0, (), "beta on the null space of the alpha_i depends on free parameters")
    fin = within_size(MAX_SYMBOLIC_NODES, [*alphas, cm.beta], lambda: finsler(alphas, cm.beta), undecided_fin) if symbolic else finsler(alphas, cm.beta)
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
        ex = within_size(MAX_SYMBOLIC_NODES, [alpha, cm.beta], lambda: exact_bound(alpha, cm.beta), undecided_ex) if symbolic else exact_bound(alpha, cm.beta)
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
            if exact_txt is None and is_exact_matrix(alphas[0], cm.beta):
                exact_txt = _exact_root_text(alphas[0], cm.beta, kstar)
            bounds[g] = GainBound(lower, None, True, exact_txt)
        elif ex.feasible is False:
            bounds[g] = GainBound(None, None, True, None)
    if not symbolic:
        _cross_check_core(cm, fin, ex, tbt)
    if not symbolic and fin.feasible is not None and (not one_gain or opts.force_lmi):
        lmi_res = _solve_lmi(alphas, cm.beta, opts)
        method = Method.LMI
        from .lmi import LmiOutcome

        if lmi_res.outcome is LmiOutcome.FEASIBLE and not fin.feasible:
            raise InternalError(
                "the LMI returned verified gains although Finsler's test says"
                f" no gain exists ({fin.detail})"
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
            # The solver only proves that no gains reach its margin eps; when Finsler (exact)
            # says gains exist, feasibility stays open (given gains may still settle it).
            feasible = None if fin.feasible else False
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

    def done(verdict: Verdict, reason: Reason, *, symbolic: bool = False) -> CheckResult:
        return CheckResult(
            path=system.spec.path, system=system.name, n=system.n, m=system.m,
            checks=tuple(checks), gains=cm.gains, matrices=cm, finsler=fin,
            two_by_two=tbt, exact=ex, method=method, bounds=bounds, feasible=feasible,
            given_gains=given_f, given_min_eig=given_min, given_ok=given_ok, lmi=lmi_res,
            linearization=lin, scan=scan, warnings=tuple(warnings), verdict=verdict,
            reason_code=reason.value, eta_skew_norm=skew_norm, symbolic=symbolic,
            classical=classical_route(system, cm) if paper else None, spec_claim=system.spec.claim,
            theorem_only=opts.theorem_only,
        )

    undecided_check = np.array([any(c.status is CheckStatus.UNDECIDED for c in checks)])
    # (4) shown to hold: Theorem 1 needs it for a marginal linearization (docs/method.md, "Verdict").
    kinetic_holds = np.array([any(c.id == "kinetic_pde" and c.status is CheckStatus.PASS for c in checks)])

    def judge(linearization: int = -1, *, symbolic: bool = False) -> tuple[Verdict, Reason]:
        if symbolic:
            # A decided "no gain" is a fail whatever the cases of (14) are.
            undecided = feasible is None or (bool(feasible) and tbt is not None and not tbt.decided)
            feas = -1 if undecided else int(bool(feasible))
        else:
            feas = -1 if feasible is None else int(feasible)
        v, r = decide_verdict(
            model_failed=np.array([False]),
            feasible=np.array([feas]),
            skew=np.array([bool(skew_nonzero)]),
            linearization=np.array([linearization]),
            gains_ok=None if given is None else np.array([-1 if given_ok is None else int(given_ok)]),
            model_undecided=undecided_check,
            kinetic=kinetic_holds,
            theorem_only=opts.theorem_only,
            symbolic=symbolic,
        )
        return _VERDICTS[int(v[0])], REASONS[int(r[0])]

    # -- symbolic mode ---------------------------------------------------------
    if symbolic:
        rho_sign = sign_of(tbt.rho) if tbt is not None and not tbt.rho.free_symbols else None
        if feasible is None and rho_sign is not None and rho_sign <= 0:
            # n = 2, one gain: rho = w^T beta w on null(alpha) decides alone
            # (docs/method.md, "Feasibility before choosing gains").
            feasible = False
        return done(*judge(symbolic=True), symbolic=True)

    # -- verdict on (8) --------------------------------------------------------
    verdict, why = judge()
    if why in (Reason.INFEASIBLE, Reason.GAINS_VIOLATE, Reason.LMI_INCONCLUSIVE):
        return done(verdict, why)
    if feasible is None and given_ok:
        feasible = True  # the given gains satisfy (8): that settles feasibility

    # -- the linearized closed loop decides --------------------------------------
    probe = given_f if given_f is not None else _probe(cm.gains, bounds, lmi_res)
    if opts.linearize and not opts.theorem_only:
        exact_gains = given if given is not None else {g: sp.Rational(v) for g, v in probe.items()}
        lin = _linearize(system, cm, probe, exact_gains)
        _cross_check_linearization(system, cm, probe, lin)
        lin = _with_performance(system, cm, lin, opts.thresholds)
        lin = _with_modes(system, cm, lin)
        perf = lin.performance
        if perf is not None:
            warnings.extend(Warning_(c, perf.warning_message(c)) for c in perf.warning_codes)
    if opts.scan and one_gain:
        scan = _scan(system, cm, bounds, opts)
    code = -1 if lin is None else LIN_CODES.index(lin.verdict.value)
    return done(*judge(code))


_VERDICTS = (Verdict.PASS, Verdict.FAIL, Verdict.INCONCLUSIVE)


def _nonzero_function(entries: list[sp.Expr]) -> bool | None:
    """Whether some entry is not identically zero as a function of the free parameters.

    A nonzero value at a seeded random point proves it; all zeros at three points
    are confirmed by expansion when the entries are small enough to expand (None otherwise).
    """
    import random

    from ..base.exact import expandable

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
    if not all(expandable(e) for e in entries):
        return None
    return not all(sp.expand(e) == 0 for e in entries) and None


def is_exact_matrix(*mats: sp.Matrix) -> bool:
    """Every entry of every matrix is rational."""
    return all(is_exact(e) for Mx in mats for e in Mx)


def _exact_root_text(alpha: sp.Matrix, beta: sp.Matrix, kstar: float) -> str | None:
    """The exact bound k* of a rational one-gain design whose bound came out as a float.

    ``C(k*) = k* alpha + beta`` is singular, so k* is a real root r of
    ``det(k alpha + beta)``.  r is taken only when it is the one root within
    ``delta = 1e-6 max(1, |r|)`` of the float k*, ``C(r + delta) > 0`` and
    ``C(r - delta)`` is not (Sylvester, exact): then k* lies in that window and
    equals r (docs/method.md, "Exact bound for one gain, any n").  Returns the
    text of r when it is rational, else None (also when the matrices are beyond the
    size bounds of exact algebra, :func:`idapbc_cli.base.exact.exact_algebra_ok`).
    """
    from ..base.exact import exact_algebra_ok

    def find() -> str | None:
        k = sp.Symbol("k")
        p = sp.Poly((k * alpha + beta).det(method="berkowitz"), k, domain="QQ")
        if p.is_zero or p.degree() < 1:
            return None
        roots = [r for r in sp.real_roots(p) if r.is_Rational]
        near = [r for r in roots if abs(float(r) - kstar) <= 1e-9 * max(1.0, abs(kstar))]
        if len(near) != 1:
            return None
        r = near[0]
        delta = sp.Rational(1, 10**6) * max(sp.Integer(1), abs(r))
        others = [x for x in set(sp.real_roots(p)) if x != r and abs(float(x) - float(r)) <= float(delta)]
        if others:
            return None
        if positive_definite(r * alpha + beta + delta * alpha) is not True:
            return None
        if positive_definite((r - delta) * alpha + beta) is not False:
            return None
        return str(r)

    return find() if exact_algebra_ok(alpha.shape[0], [alpha, beta]) else None


def _probe(
    gains: tuple[str, ...], bounds: Mapping[str, GainBound], lmi_res: LmiResult | None
) -> dict[str, float]:
    """The gains the linearization is judged at: :func:`idapbc_cli.analysis.numeric.probe` at one point.

    Twice the LMI's gains for several gains (1 where one is ~0), else twice each
    lower bound (1 where it is 0 or missing); the rule the sweep applies per point
    (docs/method.md, "Verdict").
    """
    from . import numeric as num

    lmi = None
    if lmi_res is not None and lmi_res.gains is not None:
        lmi = {g: np.array([float(k)]) for g, k in zip(gains, lmi_res.gains, strict=True)}
    lows = {}
    for g in gains:
        b = bounds.get(g)
        lows[g] = np.array([b.lower if b is not None and b.lower is not None else np.nan])
    return {g: float(v[0]) for g, v in num.probe(gains, lows, lmi_gains=lmi).items()}


def _kv_exact(system: System) -> sp.Matrix:
    """Kv grounded, exact (:meth:`idapbc_cli.model.system.System.kv_at_qd`)."""
    return system.kv_at_qd()


def _kv(system: System) -> np.ndarray:
    """Kv as floats (:meth:`idapbc_cli.model.system.System.kv_floats`)."""
    return np.asarray(system.kv_floats(), dtype=float)


def _H(cm: ConditionMatrices, gains: Mapping[str, float]) -> np.ndarray:
    H = np.zeros(cm.beta.shape, dtype=float)
    for g in cm.gains:
        H = H + gains[g] * to_numpy(cm.alpha[g])
    return H


def _exact_A_cl(system: System, cm: ConditionMatrices, gains: Mapping[str, sp.Expr]) -> sp.Matrix | None:
    """A_cl of (10) in sympy numbers; see :func:`idapbc_cli.analysis.acl.exact_closed_loop`."""
    from .acl import exact_closed_loop

    return exact_closed_loop(cm, gains, _kv_exact(system))


def _linearize(
    system: System, cm: ConditionMatrices, gains: Mapping[str, float], exact_gains: Mapping[str, sp.Expr] | None = None
) -> Linearization:
    """The 50-digit verdict on A_cl, decided exactly when every entry is rational (docs/method.md)."""
    from .closed_loop import ClosedLoopError, assess, cm_linearize

    Kv = _kv(system)
    try:
        A = cm_linearize(cm, gains, Kv)
    except ClosedLoopError as exc:  # caused by the file: point at the key it comes from
        raise ClosedLoopError(exc.message, _key_position(system, exc.matrix), exc.matrix) from None
    exact = None if exact_gains is None else _exact_A_cl(system, cm, exact_gains)
    return assess(A, gains, Kv, exact=exact)


def _with_performance(system: System, cm: ConditionMatrices, lin: Linearization, thresholds: Thresholds) -> Linearization:
    """``lin`` with its figures, K and warnings (:func:`idapbc_cli.performance.performance`).

    The figures inform and never decide: where they cannot be formed at q_d (G^T G
    singular, so the law's P_G^+ has no value there; a model check says why), ``lin``
    stays without them.
    """
    from .performance import performance

    try:
        perf = performance(
            system, cm, lin.gains, np.array(lin.Kv, dtype=float), lin.eigenvalues, lin.max_real_part, thresholds
        )
    except np.linalg.LinAlgError:
        return lin
    return replace(lin, performance=perf)


def _with_modes(system: System, cm: ConditionMatrices, lin: Linearization) -> Linearization:
    """``lin`` with its undamped modes named when it is marginal (:func:`idapbc_cli.analysis.modes.marginal_modes`)."""
    from .closed_loop import Stability, cm_linearize
    from .modes import marginal_modes

    if lin.verdict is not Stability.MARGINAL:
        return lin
    A = cm_linearize(cm, lin.gains, np.array(lin.Kv, dtype=float))
    modes = marginal_modes(
        A, lin.eigenvalues, lin.zero_tol, to_numpy(cm.Md), to_numpy(cm.G), [str(c) for c in system.q]
    )
    return replace(lin, modes=modes)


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
    from .closed_loop import ClosedLoopError, cm_linearize, scan_hurwitz

    g = cm.gains[0]
    Kv = _kv(system)
    if opts.scan_range is not None:
        lo, hi = opts.scan_range
    else:
        b = bounds.get(g)
        base = b.lower if b is not None and b.lower else 1.0
        lo, hi = base / 100, base * 1e4
    try:
        return scan_hurwitz(lambda k: cm_linearize(cm, {g: k}, Kv), lo, hi, gain=g, Kv=Kv)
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
        n = opts.naming
        raise UsageError(f"{n.value('objective', 'max-margin')} needs {n('k_max')} (the bound on every gain)")
    # Per-gain infima come exactly from classify.per_gain_infimum, not from extra SDPs.
    return solve_lmi([to_numpy(a) for a in alphas], to_numpy(beta), objective, k_max=opts.k_max, with_infimum=False)


def _cross_check(tbt: TwoByTwo, ex: ExactBound, fin: FinslerResult) -> None:
    """(15), the exact bound and Finsler must agree; disagreement is a bug."""
    if not tbt.decided or ex.feasible is None:
        return
    if (tbt.bound15 is not None) != bool(ex.feasible) or bool(ex.feasible) != bool(fin.feasible):
        raise InternalError(
            f"formula (15) ({tbt.bound15}), the exact bound ({ex.bound}) and"
            f" Finsler's test ({fin.feasible}) disagree on feasibility"
        )
    if tbt.bound15 is not None and ex.bound is not None:
        b15 = max(_num(tbt.bound15), 0.0)
        bx = max(float(sp.N(ex.bound, 30)) if isinstance(ex.bound, sp.Basic) else float(ex.bound), 0.0)
        if not math.isclose(b15, bx, rel_tol=1e-9, abs_tol=1e-12 * max(1.0, abs(bx))):
            raise InternalError(f"formula (15) gives {b15!r} but the exact bound is {bx!r}")


__all__ = [
    "SCHEMA",
    "Case",
    "analyse",
    "CheckOptions",
    "CheckResult",
    "GainBound",
    "Method",
    "Verdict",
    "Warning_",
    "check_system",
    "fmt_num",
    "load_system",
    "run_check",
]


# ---------------------------------------------------------------------------
# Cross-checks against the float core (a disagreement is a bug: InternalError)
# ---------------------------------------------------------------------------

#: Relative agreement asked of two routes to the same figure.
AGREE_RTOL = 1e-9
#: Relative shift of beta under which a float decision must not change to be compared.
_ROBUST = 1e-8


def _close(a: float, b: float, scale: float) -> bool:
    return math.isclose(a, b, rel_tol=AGREE_RTOL, abs_tol=AGREE_RTOL * max(1.0, scale))


def _cross_check_core(
    cm: ConditionMatrices, fin: FinslerResult, ex: ExactBound | None, tbt: TwoByTwo | None
) -> None:
    """Finsler, the exact bound and rho of check's route against :mod:`idapbc_cli.analysis.numeric`.

    A feasibility decision is compared only where the float core decides the same
    with beta shifted by ``+-1e-8 |beta| I`` (away from the boundary, where exact and
    float decisions may legitimately differ within the tolerance).
    """
    from . import numeric as num

    alphas = [to_numpy(cm.alpha[g])[None] for g in cm.gains]
    B = to_numpy(cm.beta)[None]
    scale = max(1.0, float(np.max(np.abs(B))))
    shift = _ROBUST * scale * np.eye(B.shape[1])[None]
    with np.errstate(all="ignore"):
        lo, hi = bool(num.finsler(alphas, B - shift)[0]), bool(num.finsler(alphas, B + shift)[0])
    if lo == hi and fin.feasible is not None and fin.feasible != lo:
        raise InternalError(
            f"Finsler's test says {'no ' if not fin.feasible else ''}gains exist, the float core says"
            f" the opposite ({fin.detail})"
        )
    if ex is None or len(alphas) != 1:
        return
    A = alphas[0]
    with np.errstate(all="ignore"):
        feas, kstar = num.exact_bound(A, B)
    if lo == hi and ex.feasible is not None and bool(ex.feasible) != bool(feas[0]):
        raise InternalError(f"the exact bound ({ex.detail}) and the float core disagree on feasibility")
    if ex.feasible and feas[0] and ex.bound is not None:
        bx = float(sp.N(ex.bound, 30)) if isinstance(ex.bound, sp.Basic) else float(ex.bound)
        kscale = scale / max(float(np.max(np.abs(A))), 1e-300)
        if math.isfinite(bx) and not _close(max(bx, 0.0), max(float(kstar[0]), 0.0), kscale):
            raise InternalError(f"the exact bound is {bx!r} but the float core gives {float(kstar[0])!r}")
    if tbt is not None and tbt.decided and not tbt.rho.free_symbols:
        rho = float(sp.N(tbt.rho, 30))
        with np.errstate(all="ignore"):
            figs = num.two_by_two(A, B, rank_one=False)
        if not _close(rho, float(figs["rho"][0]), scale * float(np.max(np.abs(A)))):
            raise InternalError(f"rho is {rho!r} but the float core gives {float(figs['rho'][0])!r}")


def _cross_check_linearization(
    system: System, cm: ConditionMatrices, gains: Mapping[str, float], lin: Linearization
) -> None:
    """check's A_cl (closed_loop.linearize, 50 digits) against the batched float core."""
    from . import numeric as num

    M, Md, G, Gp, Jg = (to_numpy(x)[None] for x in (cm.M, cm.Md, cm.G, cm.G_perp, cm.Jg))
    J2 = None if cm.J2 is None else to_numpy(cm.J2)[None]
    C = None if cm.C is None else to_numpy(cm.C)[None]
    A = num.closed_loop_matrix(M, Md, G, Gp, Jg, _H(cm, gains)[None], _kv(system)[None], J2=J2, C=C)
    codes, mre = num.decide(A, {g: np.array([v]) for g, v in gains.items()}, _kv(system)[None])
    scale = float(np.linalg.norm(A[0]))
    core = num.LIN_VERDICTS[int(codes[0])]
    # Inside the band of zero that floats cannot resolve, the float core decides its rounded
    # A_cl (never hurwitz) and check the exact one: only the largest real parts are compared.
    ambiguous = abs(float(np.max(np.linalg.eigvals(A[0]).real))) <= num.AMBIGUOUS_RTOL * max(1.0, scale)
    differ = core != lin.verdict.value and not ambiguous
    if differ or not _close(float(mre[0]), lin.max_real_part, scale):
        raise InternalError(
            f"the linearization at {gains} is {lin.verdict.value} (max Re {lin.max_real_part!r}) but"
            f" the float core says {num.LIN_VERDICTS[int(codes[0])]} (max Re {float(mre[0])!r})"
        )


def out_of_time(path: str, name: str, n: int, m: int, gains: tuple[str, ...], detail: str) -> CheckResult:
    """The inconclusive result of a file whose deadline ran out (:mod:`idapbc_cli.base.deadline`).

    Its one check, ``deadline``, is undecided with ``detail`` (which names the step);
    the reason is ``out-of-time``.  Nothing else is decided.
    """
    from types import SimpleNamespace

    who = SimpleNamespace(spec=SimpleNamespace(path=path), name=name, n=n, m=m, gain_names=gains)
    return _fail_early(
        who,  # type: ignore[arg-type]
        [Check("deadline", CheckStatus.UNDECIDED, detail)],
        Reason.OUT_OF_TIME.value,
        Verdict.INCONCLUSIVE,
    )


def identity_of(path: str | Path) -> tuple[str, str, int, int, tuple[str, ...]]:
    """Path, name, n, m and gains of a file whose loading ran out of time, for :func:`out_of_time`.

    From the file's structure alone (no expression is built); what cannot be read counts as 1.
    """
    try:
        spec = load_spec(path, partial=True)
        n = max(1, len(spec.coordinates))
        m = max(1, len(spec.G[0]) if spec.G else 1)
        return spec.path, spec.name or Path(path).stem, n, m, tuple(g for g, _, _ in spec.gains or ())
    except Exception:  # noqa: BLE001 - the file is reported as out of time either way
        return str(path), Path(path).stem, 1, 1, ()


def analyse(
    system: System,
    cm: ConditionMatrices,
    *,
    gains: Mapping[str, float | sp.Expr] | None = None,
    options: Any = None,
    force: bool = False,
    with_target: bool = True,
) -> CorrectionAnalysis | None:
    """The corrected design of ``system``, judged by check's pipeline (:func:`idapbc_cli.analysis.check.check_corrected`).

    Parameters
    ----------
    system
        A built system without free parameters.
    cm
        Its condition matrices at q_d.
    gains
        Gain name -> value to judge at (overrides the file's ``gains:``, as ``--gain`` does).
    options
        A :class:`idapbc_cli.analysis.check.CheckOptions` (default: the defaults); ``gains`` is applied on top.
    force
        Analyse the minimum-norm C even when the file has no ``correction:`` key.
    with_target
        Solve the target-M_d(q_d) LMI when no C exists.

    Returns
    -------
    CorrectionAnalysis or None
        None when the file has no ``correction:`` key and ``force`` is False.
    """
    from dataclasses import replace

    from .correction import CorrectionAnalysis, correction_for

    corr = correction_for(system, cm, force=force, with_target=with_target)
    if corr is None:
        return None
    if not corr.exists:
        return CorrectionAnalysis(corr, None, corr.target)
    opts = options if options is not None else CheckOptions()
    if gains is not None:
        opts = replace(opts, gains={**dict(opts.gains), **{g: v for g, v in gains.items()}})
    return CorrectionAnalysis(corr, check_corrected(system, cm, corr, opts), None)
