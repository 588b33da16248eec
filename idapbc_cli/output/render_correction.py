"""Renderers of the exactness correction: pure functions from a CorrectionAnalysis to lines.

docs/method.md, "The exactness correction": what the corrected law
``u_C = u - C (q - q_d)`` is and why condition (8) with ``beta_C`` is then
sufficient.  Nothing here computes: every figure comes from
:class:`idapbc_cli.analysis.correction.CorrectionAnalysis` (built by
:func:`idapbc_cli.analysis.correction.analyse`).  Numbers go through the formatters of
:mod:`idapbc_cli.output.render` (``num``, ``exact_and_float``, ``matrix_text``), so
exact rationals stand beside floats as in the rest of check's output.

* :func:`correction_text_lines`: plain lines in the style of ``idapbc check``'s
  text (a section title, then two-space indented ``label: value`` lines).
  They contain square brackets: print them with rich's ``markup=False``.
* :func:`correction_markdown_lines`: the same content as markdown (LaTeX in
  ``$$`` blocks), for the report and job summaries.
* :func:`corrected_reason`: the sentence of the corrected law's verdict, made
  from the reason code of check's one pipeline (:func:`idapbc_cli.analysis.check.check_corrected`);
  :func:`hint_text`: the one line a failing check adds about the correction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import sympy as sp

from . import render as _render

if TYPE_CHECKING:
    from ..analysis.check import CheckResult
    from ..analysis.closed_loop import Linearization
    from ..analysis.correction import CorrectionAnalysis

__all__ = [
    "corrected_reason", "correction_markdown_lines", "correction_text_lines", "gains_text", "hint_text",
    "linearization_text",
]

_LAW = "u_C = u - C (q - q_d)"


def gains_text(gains: dict[str, float]) -> str:
    """``k = 1390.75`` / ``k1 = 2, k2 = 4`` (6 significant figures)."""
    return ", ".join(f"{g} = {_render.num(v)}" for g, v in gains.items())


def _eig(z: complex) -> str:
    if z.imag == 0:
        return _render.num(z.real, 4)
    sign = "+" if z.imag > 0 else "-"
    return f"{_render.num(z.real, 4)} {sign} {_render.num(abs(z.imag), 4)}i"


def _bounds(r: CheckResult) -> str:
    """``k > 695.377`` per gain of the corrected (8) (``no k works`` without an admissible value)."""
    return ", ".join(
        f"no {g} works" if b.lower is None else f"{g} > {b.lower:.6g}" for g, b in r.bounds.items()
    )


def _sentence(r: CheckResult, law: str) -> str:
    """The corrected verdict's sentence from its reason code (docs/method.md, "Verdict")."""
    from ..analysis.reasons import reason_text
    from ..analysis.verdict import Reason
    from ..base.exact import fmt_num

    code = Reason(r.reason_code)
    bounds = _bounds(r)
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
    from ..base.exact import fmt_num

    law = "with u_C = u - C (q - q_d), (8) is sufficient"
    if r.feasible is False:
        return f"{law}, but it holds for no gains"
    bounds = ", ".join(
        f"no {g} works" if b.lower is None else f"{g} > {fmt_num(float(b.lower), 5)}" for g, b in r.bounds.items()
    )
    line = f"{law}: {bounds}"
    if r.linearization is not None:
        line += f", linearization {r.linearization.verdict.value}"
    return line


def linearization_text(lin: Linearization, given: bool) -> str:
    """``at k = 1390.75 (probe), Kv = [[1.0]]: hurwitz (max Re = -0.09794)``."""
    where = "given" if given else "probe"
    return (
        f"at {gains_text(lin.gains)} ({where}), Kv = {lin.Kv}: {lin.verdict.value}"
        f" (max Re = {_render.num(lin.max_real_part, 4)})"
    )


def _bound_lines(a: CorrectionAnalysis) -> list[tuple[str, str]]:
    """(gain, ``k > 695.377 (= 36855/53)``) per gain of the corrected (8)."""
    out = []
    for g, lo in a.lower().items():
        if lo is None:
            out.append((g, f"no admissible {g}"))
            continue
        if isinstance(lo, sp.Basic):
            text = f"{g} > {_render.num(lo)}"
            if lo.is_Rational and not lo.is_Integer:
                text += f"  (= {lo})"
        else:
            text = f"{g} > {_render.num(float(lo))}"
        out.append((g, text))
    return out


def _target_matrix(rows: tuple[tuple[float, ...], ...], digits: int) -> sp.Matrix:
    """The target M_d with solver noise (below 1e-9 of the largest entry) shown as 0."""
    top = max((abs(x) for r in rows for x in r), default=0.0)
    return sp.Matrix([[sp.Float(x, digits) if abs(x) > 1e-9 * top else sp.S.Zero for x in r] for r in rows])


def _source(a: CorrectionAnalysis) -> str:
    return "minimum-norm C" if a.correction.source.value == "min-norm" else "the file's C"


def correction_text_lines(a: CorrectionAnalysis) -> list[str]:
    """The correction in check's text style, one string per line (no trailing newlines).

    Parameters
    ----------
    a
        From :func:`idapbc_cli.analysis.correction.analyse`.

    Returns
    -------
    list of str
        A title line ``Exactness correction: ...`` and indented lines labelled
        ``C``, ``beta_C``, ``|skew J_C|``, ``Finsler``, ``case``, ``bound``,
        ``linearization``, ``eigenvalues``, ``verdict (corrected)``; without a
        C: ``reason``, ``|X - X^T|/2`` and ``target M_d(q_d)``.
    """
    c = a.correction
    if not a.exists:
        out = ["Exactness correction: no C makes J_C symmetric for this M_d"]
        out.append(f"  reason: {c.reason}")
        out.append(f"  |X - X^T|/2 = {_render.num(c.asymmetry, 4)}   (X = Jg M^-1 M_d G_perp^T at q_d)")
        t = a.target
        if t is not None and t.found and t.Md is not None:
            rows = _render.matrix_text(_target_matrix(t.Md, 4), 4)
            pad = " " * len("  target M_d(q_d) = ")
            out += [("  target M_d(q_d) = " if i == 0 else pad) + row for i, row in enumerate(rows)]
            out.append(f"  {t.reason}")
        elif t is not None:
            out.append(f"  target M_d(q_d): none ({t.reason})")
        return out
    out = [f"Exactness correction: {_LAW}  ({_source(a)})"]
    for label, Mx in (("C", c.C), ("beta_C", c.beta)):
        rows = _render.matrix_text(Mx)
        pad = " " * (len(label) + 5)
        out += [("  " + label + " = " if i == 0 else pad) + row for i, row in enumerate(rows)]
    out.append(f"  |skew J_C| = {_render.num(c.skew_residual, 4)}   (J_C = M M_d^-1 (D + G C) at q_d)")
    cond = a.result
    if cond is not None:
        if cond.finsler is not None:
            out.append(f"  Finsler: {cond.finsler.detail}")
        tbt = cond.two_by_two
        if tbt is not None:
            cases = ", ".join(x.value for x in tbt.cases) if tbt.cases else "undecided"
            out.append(f"  case {cases}   rho = {_render.exact_and_float(tbt.rho, 5)}")
        bounds = _bound_lines(a)
        if bounds:
            out.append("  bound: " + "; ".join(t for _, t in bounds))
    lin = a.linearization
    if lin is not None:
        out.append(f"  linearization {linearization_text(lin, a.gains_given)}")
        out.append("  eigenvalues: " + ", ".join(_eig(z) for z in lin.eigenvalues))
        if lin.performance is not None:
            out += _render.performance_lines(lin.performance)
    if a.result is not None and a.result.scan is not None:
        out.append(f"  scan (corrected A_cl): {a.result.scan.describe()}")
    out.append(f"  verdict (corrected): {str(a.verdict).upper()}  {a.reason}")
    return out


def correction_markdown_lines(a: CorrectionAnalysis, heading: str | None = "### Exactness correction") -> list[str]:
    """The correction as markdown lines (LaTeX in ``$$`` blocks), ending with a blank line.

    Parameters
    ----------
    a
        From :func:`idapbc_cli.analysis.correction.analyse`.
    heading
        The section heading; None for none (a caller with its own).

    Returns
    -------
    list of str
    """
    c = a.correction
    out: list[str] = [heading, ""] if heading else []
    if not a.exists:
        out += [f"No correction exists: {c.reason}.", ""]
        t = a.target
        if t is not None and t.found and t.Md is not None:
            md = _target_matrix(t.Md, 4)
            out += [f"$$M_d(q_d)^{{\\mathrm{{target}}}} = {sp.latex(md)}$$", "", f"{t.reason}.", ""]
        elif t is not None:
            out += [f"Target $M_d(q_d)$: none ({t.reason}).", ""]
        return out
    out += [
        f"Law $u_C = u - C\\,(q - q_d)$ with the {_source(a)}; $J_C = M M_d^{{-1}} (D + G C)$ is symmetric at $q_d$,"
        " so condition (8) with $\\beta_C = J_C$ is sufficient (docs/method.md, \"The exactness correction\").",
        "",
        f"$$C = {sp.latex(c.C)}, \\qquad \\beta_C = {sp.latex(c.beta)}$$",
        "",
        f"- $|\\mathrm{{skew}}\\,J_C|_F$ = {_render.num(c.skew_residual, 4)}",
    ]
    cond = a.result
    if cond is not None:
        if cond.finsler is not None:
            out.append(f"- Finsler: {cond.finsler.detail}")
        tbt = cond.two_by_two
        if tbt is not None:
            cases = ", ".join(x.value for x in tbt.cases) if tbt.cases else "undecided"
            out.append(f"- case (14): **{cases}**; rho = {_render.exact_and_float(tbt.rho)}")
        for _, text in _bound_lines(a):
            out.append(f"- bound: {text}")
    lin = a.linearization
    if lin is not None:
        out.append(f"- linearization {linearization_text(lin, a.gains_given)}")
        out.append("- eigenvalues: " + ", ".join(_eig(z) for z in lin.eigenvalues))
        if lin.performance is not None:
            out += _render.performance_lines(lin.performance, "- ")
    out += ["", f"Corrected verdict: **{str(a.verdict).upper()}**: {a.reason}", ""]
    return out
