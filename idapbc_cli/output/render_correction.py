"""Renderers of the exactness correction: pure functions from a CorrectionAnalysis to lines.

docs/method.md, "The exactness correction": what the corrected law
``u_C = u - C (q - q_d)`` is and why condition (8) with ``beta_C`` is then
sufficient.  Nothing here computes: every figure comes from
:class:`idapbc_cli.analysis.correction.CorrectionAnalysis` (built by
:func:`idapbc_cli.analysis.check.analyse`).  Numbers go through the formatters of
:mod:`idapbc_cli.base.fmt` (``num``, ``exact_and_float``, ``matrix_text``), so
exact rationals stand beside floats as in the rest of check's output.

* :func:`correction_text_lines`: plain lines in the style of ``idapbc check``'s
  text (a section title, then two-space indented ``label: value`` lines).
  They contain square brackets: print them with rich's ``markup=False``.
* :func:`correction_markdown_lines`: the same content as markdown (LaTeX in
  ``$$`` blocks), for the report and job summaries.
The sentences of the corrected verdict and the hint of a failing check are
data of the result (:func:`idapbc_cli.analysis.reasons.corrected_reason`,
:func:`idapbc_cli.analysis.reasons.hint_text`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import sympy as sp

from ..base.fmt import exact_and_float, fmt_num, matrix_text, num
from .figures_text import performance_lines

if TYPE_CHECKING:
    from ..analysis.closed_loop import Linearization
    from ..analysis.correction import Correction, CorrectionAnalysis

__all__ = [
    "correction_line", "correction_markdown_lines", "correction_text_lines", "gains_text",
    "linearization_text",
]

_LAW = "u_C = u - C (q - q_d)"


def gains_text(gains: dict[str, float]) -> str:
    """``k = 1390.75`` / ``k1 = 2, k2 = 4`` (6 significant figures)."""
    return ", ".join(f"{g} = {num(v)}" for g, v in gains.items())


def correction_line(corr: Correction) -> str:
    """``corrected: u_C = u - C (q - q_d) with C = ...`` (exact text where C is exact), as ``simulate`` prints it."""
    from ..analysis.correction import CorrectionSource

    rows = corr.C_text()
    floats = "[" + ", ".join("[" + ", ".join(fmt_num(x) for x in row) + "]" for row in corr.C_float().tolist()) + "]"
    text = floats if rows is None else "[" + ", ".join("[" + ", ".join(r) + "]" for r in rows) + "]"
    if rows is not None and text != floats:
        text += f" = {floats}"
    where = "minimum-norm" if corr.source is CorrectionSource.MIN_NORM else "from the file"
    return f"corrected: {_LAW} with C = {text} ({where})"


def _eig(z: complex) -> str:
    if z.imag == 0:
        return num(z.real, 4)
    sign = "+" if z.imag > 0 else "-"
    return f"{num(z.real, 4)} {sign} {num(abs(z.imag), 4)}i"


def linearization_text(lin: Linearization, given: bool) -> str:
    """``at k = 1390.75 (probe), Kv = [[1.0]]: hurwitz (max Re = -0.09794)``."""
    where = "given" if given else "probe"
    return (
        f"at {gains_text(lin.gains)} ({where}), Kv = {lin.Kv}: {lin.verdict.value}"
        f" (max Re = {num(lin.max_real_part, 4)})"
    )


def _bound_lines(a: CorrectionAnalysis) -> list[tuple[str, str]]:
    """(gain, ``k > 695.377 (= 36855/53)``) per gain of the corrected (8)."""
    out = []
    for g, lo in a.lower().items():
        if lo is None:
            out.append((g, f"no admissible {g}"))
            continue
        if isinstance(lo, sp.Basic):
            text = f"{g} > {num(lo)}"
            if lo.is_Rational and not lo.is_Integer:
                text += f"  (= {lo})"
        else:
            text = f"{g} > {num(float(lo))}"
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
        From :func:`idapbc_cli.analysis.check.analyse`.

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
        out.append(f"  |X - X^T|/2 = {num(c.asymmetry, 4)}   (X = Jg M^-1 M_d G_perp^T at q_d)")
        t = a.target
        if t is not None and t.found and t.Md is not None:
            rows = matrix_text(_target_matrix(t.Md, 4), 4)
            pad = " " * len("  target M_d(q_d) = ")
            out += [("  target M_d(q_d) = " if i == 0 else pad) + row for i, row in enumerate(rows)]
            out.append(f"  {t.reason}")
        elif t is not None:
            out.append(f"  target M_d(q_d): none ({t.reason})")
        return out
    out = [f"Exactness correction: {_LAW}  ({_source(a)})"]
    for label, Mx in (("C", c.C), ("beta_C", c.beta)):
        rows = matrix_text(Mx)
        pad = " " * (len(label) + 5)
        out += [("  " + label + " = " if i == 0 else pad) + row for i, row in enumerate(rows)]
    out.append(f"  |skew J_C| = {num(c.skew_residual, 4)}   (J_C = M M_d^-1 (D + G C) at q_d)")
    cond = a.result
    if cond is not None:
        if cond.finsler is not None:
            out.append(f"  Finsler: {cond.finsler.detail}")
        tbt = cond.two_by_two
        if tbt is not None:
            cases = ", ".join(x.value for x in tbt.cases) if tbt.cases else "undecided"
            out.append(f"  case {cases}   rho = {exact_and_float(tbt.rho, 5)}")
        bounds = _bound_lines(a)
        if bounds:
            out.append("  bound: " + "; ".join(t for _, t in bounds))
    lin = a.linearization
    if lin is not None:
        out.append(f"  linearization {linearization_text(lin, a.gains_given)}")
        out.append("  eigenvalues: " + ", ".join(_eig(z) for z in lin.eigenvalues))
        if lin.performance is not None:
            out += performance_lines(lin.performance)
        from .modes_text import modes_lines

        out += modes_lines(lin.modes)
    if a.result is not None and a.result.scan is not None:
        out.append(f"  scan (corrected A_cl): {a.result.scan.describe()}")
    out.append(f"  verdict (corrected): {str(a.verdict).upper()}  {a.reason}")
    return out


def correction_markdown_lines(a: CorrectionAnalysis, heading: str | None = "### Exactness correction") -> list[str]:
    """The correction as markdown lines (LaTeX in ``$$`` blocks), ending with a blank line.

    Parameters
    ----------
    a
        From :func:`idapbc_cli.analysis.check.analyse`.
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
        f"- $|\\mathrm{{skew}}\\,J_C|_F$ = {num(c.skew_residual, 4)}",
    ]
    cond = a.result
    if cond is not None:
        if cond.finsler is not None:
            out.append(f"- Finsler: {cond.finsler.detail}")
        tbt = cond.two_by_two
        if tbt is not None:
            cases = ", ".join(x.value for x in tbt.cases) if tbt.cases else "undecided"
            out.append(f"- case (14): **{cases}**; rho = {exact_and_float(tbt.rho)}")
        for _, text in _bound_lines(a):
            out.append(f"- bound: {text}")
    lin = a.linearization
    if lin is not None:
        out.append(f"- linearization {linearization_text(lin, a.gains_given)}")
        out.append("- eigenvalues: " + ", ".join(_eig(z) for z in lin.eigenvalues))
        if lin.performance is not None:
            out += performance_lines(lin.performance, "- ")
        from .modes_text import modes_lines

        out += ["- " + line for line in modes_lines(lin.modes, "")]
    out += ["", f"Corrected verdict: **{str(a.verdict).upper()}**: {a.reason}", ""]
    return out
