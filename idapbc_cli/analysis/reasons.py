"""Reason codes in words: the sentence that explains a check's verdict.

:func:`idapbc_cli.analysis.verdict.decide` gives a reason code; this module turns the
code and the figures of a :class:`~idapbc_cli.analysis.check.CheckResult` into the one
sentence that ``check`` prints after ``verdict:`` (and that JSON, markdown and
the summary table carry).  It is a pure function of the result.  The sentences
name no command-line option: the CLI adds those where it needs to.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ..base.fmt import fmt_num
from .verdict import Reason

if TYPE_CHECKING:
    from .check import CheckResult
    from .correction import CorrectionAnalysis

__all__ = ["bounds_phrase", "corrected_reason", "gains_text", "hint_text", "reason_text"]


def gains_text(gains: Mapping[str, float] | None) -> str:
    """``k1 = 3, k2 = 4.5`` (6 significant digits)."""
    return ", ".join(f"{k} = {fmt_num(v)}" for k, v in (gains or {}).items())


def _condition_text(r: CheckResult) -> str:
    return "; ".join(b.describe(k) for k, b in r.bounds.items()) or "some gains"


def reason_text(r: CheckResult) -> str:
    """The sentence for ``r.reason_code`` (see :class:`idapbc_cli.analysis.verdict.Reason`)."""
    if r.paper is not None and r.correction is not None:
        # The corrected law decided (check --correct): its own sentence.
        return r.correction.reason
    code = Reason(r.reason_code)
    if code is Reason.OUT_OF_TIME:
        why = next((c.detail for c in r.checks if c.id == "deadline"), "the deadline ran out")
        return f"{why} (raise it with --deadline, or deadline= in the API), so nothing is decided"
    if code is Reason.MODEL:
        c = next(c for c in r.checks if c.status.value == "fail")
        return f"model check '{c.id}' failed: {c.detail}"
    if code is Reason.UNDECIDED:
        return "free parameters keep the signs undecided: see the symbolic alpha and beta"
    if code is Reason.SYMBOLIC_FEASIBLE:
        return "condition (8) can be satisfied for the free parameters as given"
    if code is Reason.INFEASIBLE:
        if r.symbolic:
            return "no gain can satisfy (8) for these parameters: change M_d"
        fin, lmi = r.finsler, r.lmi
        if fin is not None and fin.feasible is False:
            text = f"no gain can satisfy (8): {fin.detail}; change M_d"
            if lmi is not None:
                text += f" (the LMI agrees: {lmi.outcome.value}, {lmi.solver} status {lmi.status})"
            return text
        return "no gain can satisfy (8): " + (lmi.reason if lmi else "rho <= 0")
    if code is Reason.LMI_INCONCLUSIVE:
        return "the LMI solver gave no verified answer: " + (r.lmi.reason if r.lmi else "")
    cond = _condition_text(r)
    if code is Reason.GAINS_VIOLATE:
        return (
            f"the given gains {gains_text(r.given_gains)} violate (8): min eig of"
            f" sum k_i alpha_i + beta = {fmt_num(r.given_min_eig or 0.0, 4)} (admissible: {cond})"
        )
    if code is Reason.MODEL_UNDECIDED:
        c = next(c for c in r.checks if c.status.value == "undecided")
        return (
            f"model check '{c.id}' is undecided ({c.detail}), so the verdict cannot be pass"
            " although condition (8) and the linearization raise no objection"
        )
    given = r.given_gains is not None
    if code is Reason.NOT_SUFFICIENT:
        return (
            f"condition (8) holds for {cond}, but eta is not exact and the linearization"
            " was not run, so nothing decides stability"
        )
    if code in (Reason.THEOREM_1, Reason.THEOREM_ONLY):
        note = " (judged by condition (8) alone, as the paper does)" if code is Reason.THEOREM_ONLY else ""
        if given:
            return f"the given gains {gains_text(r.given_gains)} satisfy condition (8){note}"
        return f"condition (8) holds for {cond}{note}"
    lin = r.linearization
    assert lin is not None, code
    where = "at the given gains" if given else f"at the probe {gains_text(lin.gains)}"
    mre = fmt_num(lin.max_real_part, 3)
    if code is Reason.HURWITZ:
        return (
            f"condition (8) holds for {cond}, and the linearized closed loop {where}"
            f" is hurwitz (max Re = {mre})" + ("" if lin.performance is None else lin.performance.caveat())
        )
    if code is Reason.MARGINAL_EXACT:
        return (
            f"condition (8) holds for {cond} and eta is exact, so Theorem 1's Lyapunov"
            f" function H_d + eta exists; the linearization {where} is marginal"
            " (eigenvalues on the imaginary axis), so stability is not asymptotic"
        )
    if code is Reason.MARGINAL_KINETIC:
        return (
            f"condition (8) holds for {cond} and eta is exact, but the kinetic PDE (4) is not"
            " shown to hold, so Theorem 1's H_d + eta is not shown to be a Lyapunov function;"
            f" the linearization {where} is marginal and cannot decide"
        )
    if code is Reason.MARGINAL:
        return (
            f"condition (8) holds for {cond}, but the linearization {where} is marginal"
            " and eta is not exact, so neither Theorem 1 nor the linearization decides"
        )
    tail = ": eta is not exact here, so Theorem 1 does not apply" if not r.eta_exact else " although eta is exact"
    return (
        f"condition (8) holds for {cond}, but the closed loop is unstable {where}"
        f" (max Re = {mre}){tail}"
    )


# ---------------------------------------------------------------- the corrected law's sentences


def bounds_phrase(bounds: Mapping[str, Any], digits: int = 6) -> str:
    """``k > 695.377`` per gain (``no k works`` where no value is admissible).

    ``bounds`` maps gain names to :class:`~idapbc_cli.analysis.check.GainBound`
    (anything with a ``lower`` that is a number or None); ``digits`` significant figures.
    """
    return ", ".join(
        f"no {g} works" if b.lower is None else f"{g} > {fmt_num(float(b.lower), digits)}" for g, b in bounds.items()
    )


def _sentence(r: CheckResult, law: str) -> str:
    """The corrected verdict's sentence from its reason code (docs/method.md, "Verdict")."""

    code = Reason(r.reason_code)
    bounds = bounds_phrase(r.bounds)
    lin = r.linearization
    if r.given_gains is not None or lin is None:
        at = "the given gains"
    else:
        at = "the probe " + ", ".join(f"{g} = {fmt_num(v)}" for g, v in lin.gains.items())
    lead = f"{law}, condition (8) with beta_C holds" + (f" for {bounds}" if bounds else "")
    if code is Reason.INFEASIBLE:
        detail = f" ({r.finsler.detail})" if r.finsler is not None else ""
        return f"{law}, condition (8) with beta_C holds for no gains{detail}"
    if code is Reason.LMI_INCONCLUSIVE:
        why = f": {r.lmi.reason}" if r.lmi is not None else ""
        return f"{law}, the LMI gave no verified answer for condition (8) with beta_C{why}"
    if code is Reason.GAINS_VIOLATE:
        where = f" (it holds for {bounds})" if bounds else ""
        return f"{law}, condition (8) with beta_C fails at the given gains{where}"
    if code is Reason.THEOREM_ONLY:
        return f"{lead} (judged by condition (8) alone, as the paper does)"
    if code is Reason.THEOREM_1:
        return f"{lead}, and it is sufficient (J_C symmetric: Theorem 1); the linearization was not run"
    if code is Reason.NOT_SUFFICIENT:
        return f"{lead}, but J_C is not symmetric and the linearization was not run, so nothing decides stability"
    if code is Reason.MODEL_UNDECIDED:
        return f"{law}: {reason_text(r)}"
    if lin is None:  # pragma: no cover - every other code comes with a linearization
        return f"{law}: {reason_text(r)}"
    mre = fmt_num(lin.max_real_part, 3)
    if code is Reason.HURWITZ:
        caveat = "" if lin.performance is None else lin.performance.caveat()
        return f"{lead}; the corrected linearization is hurwitz at {at} (max Re = {mre}){caveat}"
    if code is Reason.MARGINAL_EXACT:
        return (
            f"{lead}; the corrected linearization is marginal at {at}, and eta_C is exact"
            " (J_C symmetric): stable, not asymptotically"
        )
    if code is Reason.MARGINAL_KINETIC:
        return (
            f"{lead}; the corrected linearization is marginal at {at}, and eta_C is exact (J_C"
            " symmetric) but the kinetic PDE (4) is not shown to hold, so Theorem 1 does not decide"
        )
    if code is Reason.MARGINAL:
        return f"{lead}; the corrected linearization is marginal and J_C is not symmetric"
    if code is Reason.UNSTABLE:
        return f"{lead}, but the corrected closed loop is unstable at {at} (max Re = {mre})"
    return f"{law}: {reason_text(r)}"  # pragma: no cover


def corrected_reason(a: CorrectionAnalysis) -> str:
    """One sentence: the corrected law's verdict and why, or why no C exists (and the target)."""
    c = a.correction
    if a.result is None:
        why = str(c.reason)
        if a.target is not None:
            why += f"; target M_d(q_d): {a.target.reason}"
        return why
    law = "with u_C = u - C (q - q_d)"
    if not c.exists:
        law += f" (J_C not symmetric: |skew J_C| = {c.skew_residual:.4g})"
    return _sentence(a.result, law)


def hint_text(r: CheckResult) -> str:
    """The line a check failing on eta-not-exact adds: what the corrected law ``r`` achieves.

    ``"with u_C = u - C (q - q_d), (8) is sufficient: k > 695.38, linearization hurwitz"``.
    It names no CLI flag (the caller appends ``" (run with --correct)"``).
    """

    law = "with u_C = u - C (q - q_d), (8) is sufficient"
    if r.feasible is False:
        return f"{law}, but it holds for no gains"
    line = f"{law}: {bounds_phrase(r.bounds, 5)}"
    if r.linearization is not None:
        line += f", linearization {r.linearization.verdict.value}"
    return line
