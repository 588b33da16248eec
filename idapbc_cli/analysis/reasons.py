"""Renderer of reason codes: the sentence that explains a check's verdict.

:func:`idapbc_cli.analysis.verdict.decide` gives a reason code; this module turns the
code and the figures of a :class:`~idapbc_cli.analysis.check.CheckResult` into the one
sentence that ``check`` prints after ``verdict:`` (and that JSON, markdown and
the summary table carry).  It is a pure function of the result.  The sentences
name no command-line option: the CLI adds those where it needs to.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from ..base.exact import fmt_num
from .verdict import Reason

if TYPE_CHECKING:
    from .check import CheckResult

__all__ = ["gains_text", "reason_text"]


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
