"""``idapbc report``: a markdown report of ``check`` results for a pull-request reviewer.

This module owns the report: :func:`render_report` is a pure function from
check results (with their systems) to markdown text, pinned by golden files;
:func:`make_images` computes and saves the plots (min eig of condition (8)
against the gain, with the bound marked, and a short simulation) when
matplotlib is installed; :func:`make_report` ties them together for the CLI.

Each system also gets the exactness correction of docs/method.md ("The
exactness correction"), computed with :func:`idapbc_cli.analysis.check.analyse`
(``force=True``: the report does not need ``check --correct``): a table of the
paper's design beside the corrected one, the details from
:mod:`idapbc_cli.output.render_correction`, and two plots (min eig of (8) with beta
and with beta_C, both bounds marked; the uncorrected and the corrected law
simulated from the same offset).

The text is deterministic: no timestamps, numbers to 6 significant digits
(exact rationals as ``p/q`` next to them), LaTeX from ``sympy.latex`` in
``$$`` blocks, which GitHub renders.  It is made to be read where CI puts it
(a pull-request comment, a job summary): the long sections (the system's
definition, the model checks, the eigenvalues) sit in ``<details>`` blocks
whose one-line summary says what is inside, so the page stays short.
:func:`append_step_summary` appends a report to GitHub's job summary file
(``$GITHUB_STEP_SUMMARY``).
"""

from __future__ import annotations

import html
import importlib.util
import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp

from ..analysis.check import CheckOptions, CheckResult, analyse, check_system, load_system
from ..analysis.closed_loop import Linearization
from ..analysis.correction import CorrectionAnalysis
from ..analysis.model_checks import CheckStatus
from ..analysis.performance import Thresholds
from ..base import present
from ..base.errors import IdapbcError, display_path
from ..base.exact import to_numpy
from ..base.fmt import fmt_compact, md_cell, md_code, md_fence, md_inline, md_link, md_text
from ..model.gains import with_damping
from ..model.system import System, with_annihilator
from .render_domain import domain_markdown
from .render_robust import robustness_markdown

__all__ = [
    "STEP_SUMMARY_LIMIT",
    "BuiltReport",
    "ReportEntry",
    "ReportOptions",
    "make_images",
    "make_report",
    "append_step_summary",
    "corrected_min_eig_curve",
    "min_eig_curve",
    "render_report",
    "report_correction",
    "simulation_horizon",
    "step_summary_path",
]

#: Simulated time of the simulation plots when there is no linearization to take it from (seconds).
SIM_TIME = 10.0
#: Points per axis of the report's coarse region map (2-DOF designs).
REGION_POINTS = 11
#: Points per round of the region map's Lyapunov estimate in the report.
REGION_SAMPLES = 20_000
#: Output samples of the simulation plot.
SIM_SAMPLES = 1001


@dataclass(frozen=True)
class ReportEntry:
    """One file of the report: its system and check result, or why it could not be read.

    ``correction`` is :func:`idapbc_cli.analysis.check.analyse` of the system
    (forced), or None when it could not be computed (symbolic matrices, a
    failed model check).
    """

    path: str
    system: System | None
    result: CheckResult | None
    error: str | None = None
    correction: CorrectionAnalysis | None = None
    #: The command's exit code for this file (:func:`idapbc_cli.output.exit_codes.exit_code`), shown with the verdict.
    exit_code: int | None = None


@dataclass(frozen=True)
class ReportOptions:
    """What ``idapbc report`` was asked for beyond the files."""

    set: Mapping[str, str] = field(default_factory=dict)
    gains: Mapping[str, str] = field(default_factory=dict)
    plots: bool = True
    #: Seconds simulated; None: from the decay rate (:func:`simulation_horizon`).
    t_sim: float | None = None
    #: ``--kv``: the damping gain instead of the file's (:func:`idapbc_cli.gains.damping_matrix`).
    kv: Any = None
    #: ``--slow-decay-factor`` and ``--min-damping``.
    thresholds: Thresholds = field(default_factory=Thresholds)


@dataclass(frozen=True)
class BuiltReport:
    """The report text, its entries (each with its exit code) and the images written."""

    text: str
    entries: tuple[ReportEntry, ...]
    images: tuple[Path, ...]


# ---------------------------------------------------------------------------
# Formatting
# ---------------------------------------------------------------------------


def _f(x: float | None, digits: int = 6) -> str:
    """A float to ``digits`` significant figures, ``-`` for None, no ``-0``."""
    if x is None:
        return "-"
    if isinstance(x, float) and math.isnan(x):
        return "-"
    if x == 0:
        return "0"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return fmt_compact(x, digits)


def _num(e: sp.Expr | float) -> str:
    """Exact rationals as ``p/q ≈ x``, integers plain, other numbers to 6 s.f."""
    if isinstance(e, sp.Basic):
        if e.free_symbols:
            return f"${sp.latex(e)}$"
        if e.is_Integer:
            return str(e)
        if e.is_Rational:
            return f"{e} ≈ {_f(float(e))}"
        return _f(float(sp.N(e, 30)))
    return _f(float(e))


def _cell(text: str) -> str:
    """Text safe inside a markdown table cell."""
    return text.replace("|", "\\|").replace("\n", " ")


def _tex(e: sp.Basic) -> str:
    return sp.latex(e)


def _sym_tex(name: str) -> str:
    return sp.latex(sp.Symbol(name))


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-") or "system"


def _details(summary: str, body: Sequence[str]) -> list[str]:
    """``body`` in a collapsed ``<details>`` block titled ``summary`` (plain text).

    GitHub renders markdown inside the block only after a blank line, so the
    body is framed by blank lines.
    """
    lines = list(body)
    while lines and not lines[-1]:
        lines.pop()
    return ["<details>", f"<summary>{html.escape(summary, quote=False)}</summary>", "", *lines, "", "</details>", ""]


def _eig(z: complex) -> str:
    if z.imag == 0:
        return _f(z.real)
    sign = "+" if z.imag > 0 else "-"
    return f"{_f(z.real)} {sign} {_f(abs(z.imag))}i"


_STATUS = {
    CheckStatus.PASS: "pass",
    CheckStatus.FAIL: "**FAIL**",
    CheckStatus.SKIP: "skip",
    CheckStatus.UNDECIDED: "undecided",
}


# ---------------------------------------------------------------------------
# Rendering (pure)
# ---------------------------------------------------------------------------


def render_report(
    results: Sequence[ReportEntry], *, images: Mapping[str, Mapping[str, str]], t_sim: float | None = None
) -> str:
    """Render the markdown report.

    Parameters
    ----------
    results
        One entry per file, in order.
    images
        ``entry.path`` -> ``{"min_eig": link, "simulation": link}`` (either may be
        absent); links are written as given, relative to the report.
    t_sim
        The simulated time asked for (``--t``); None: each simulation's horizon
        follows its linearization's decay rate (:func:`simulation_horizon`), and the
        report says so.

    Returns
    -------
    str
        Markdown with LaTeX in ``$$`` blocks; the same input gives the same text.
    """
    out: list[str] = ["# idapbc report", ""]
    out += _summary(results)
    for i, entry in enumerate(results, start=1):
        out += _entry(i, entry, images.get(entry.path, {}), t_sim)
    return "\n".join(out).rstrip("\n") + "\n"


def _bounds_text(r: CheckResult) -> str:
    if not r.bounds:
        return "-"
    return "; ".join(b.describe(g) for g, b in r.bounds.items())


def _summary(results: Sequence[ReportEntry]) -> list[str]:
    out = [
        "| # | system | file | case | rho | admissible gains | linearization | verdict |",
        "|---:|---|---|---|---:|---|---|---|",
    ]
    for i, e in enumerate(results, start=1):
        r = e.result
        if r is None:
            out.append(f"| {i} | - | {md_code(e.path)} | - | - | - | - | invalid input |")
            continue
        lin = r.linearization.verdict.value if r.linearization is not None else "-"
        out.append(
            f"| {i} | {md_cell(r.system)} | {md_code(r.path)} | {', '.join(r.cases) or '-'} | {_f(r.rho)}"
            f" | {_cell(_bounds_text(r))} | {lin} | **{r.verdict.value}** |"
        )
    out.append("")
    return out


def simulation_horizon(lin: Linearization | None, t_sim: float | None = None) -> tuple[float, str]:
    """The seconds a report's simulation runs, and the sentence that says why.

    ``t_sim`` when given (``--t``); else :func:`idapbc_cli.analysis.region.horizon_of`
    of the linearization at the simulated gains (10 time constants, at most 300 s),
    the one rule of ``region``; :data:`SIM_TIME` when there is no linearization.
    """
    from ..analysis.region import HORIZON_CAP, HORIZON_TIME_CONSTANTS, horizon_of

    if t_sim is not None:
        return t_sim, f"{_f(t_sim, 4)} s (as asked with --t)"
    if lin is None:
        return SIM_TIME, f"{_f(SIM_TIME, 4)} s (no linearization to take a time constant from)"
    T, tau = horizon_of(lin.eigenvalues)
    if math.isinf(tau):
        return T, f"{_f(T, 4)} s (the linearization does not decay: the cap of {HORIZON_CAP:g} s)"
    capped = " (capped)" if T < HORIZON_TIME_CONSTANTS * tau else ""
    return T, (
        f"{_f(T, 4)} s{capped}: {HORIZON_TIME_CONSTANTS:g} time constants 1/sigma = {_f(tau, 4)} s of the"
        f" linearization at these gains, at most {HORIZON_CAP:g} s"
    )


def _simulated_lin(r: CheckResult) -> Linearization | None:
    """The linearization at the gains the paper's law is simulated at."""
    return r.linearization


def _region_law(e: ReportEntry) -> tuple[str, dict[str, float] | None, bool]:
    """Which law the region map of an entry shows: the corrected one when a correction exists, else the paper's."""
    a, r = e.correction, e.result
    if a is not None and a.exists and a.gains:
        return "the corrected law u_C = u - C (q - q_d)", a.gains, True
    assert r is not None
    gains = r.given_gains if r.given_gains is not None else (r.linearization.gains if r.linearization else None)
    return "the paper's law", None if gains is None else dict(gains), False


def _entry(i: int, e: ReportEntry, imgs: Mapping[str, str], t_sim: float | None = None) -> list[str]:
    if e.result is None or e.system is None:
        return [f"## {i}. {md_code(e.path)}", "", "The file could not be checked:", "", *md_fence(e.error or ""), ""]
    r, s = e.result, e.system
    out = [f"## {i}. {md_inline(r.system)}", "", f"File: {md_code(r.path)}; n = {r.n}, m = {r.m}.", ""]
    if s.spec.source:
        out += [f"Source: {md_text(s.spec.source)}", ""]
    if s.spec.description:
        out += [md_text(s.spec.description), ""]
    out += _system_section(s)
    out += _checks_section(r)
    out += _condition_section(r)
    out += _lmi_section(r)
    out += _linearization_section(r)
    out += robustness_markdown(r.robustness)
    out += domain_markdown(r.domain)
    out += _verdict_section(r, e.exit_code)
    if e.correction is not None:
        out += _correction_section(r, e.correction)
    if imgs:
        out += ["### Plots", ""]
        if "min_eig" in imgs:
            out += [f"![min eig of condition (8) against the gain, bound marked]({md_link(imgs['min_eig'])})", ""]
        if "simulation" in imgs:
            _, why = simulation_horizon(_simulated_lin(r), t_sim)
            out += [f"![simulation of the closed loop from q_d + 0.02]({md_link(imgs['simulation'])})", ""]
            out += [md_text(f"Simulated for {why}."), ""]
        if "correction_min_eig" in imgs:
            out += [f"![min eig of condition (8) with beta and with beta_C, both bounds marked]({md_link(imgs['correction_min_eig'])})", ""]
        if "correction_simulation" in imgs:
            assert e.correction is not None
            _, why = simulation_horizon(e.correction.linearization, t_sim)
            out += [f"![the paper's law and the corrected law from q_d + 0.02]({md_link(imgs['correction_simulation'])})", ""]
            out += [md_text(f"Both laws simulated for {why} (the corrected law's)."), ""]
        if "region" in imgs:
            law, _, _ = _region_law(e)
            out += [
                f"![region map of {law}: time to converge and peak |u| from {REGION_POINTS} x {REGION_POINTS} starts]"
                f"({md_link(imgs['region'])})",
                "",
                md_text(
                    f"Region map of {law} (idapbc region, a coarse {REGION_POINTS} x {REGION_POINTS} grid over"
                    " q_d +- 1, zero momenta; dark: diverged, light: not settled; in red the boundary of the"
                    " sampled Lyapunov estimate, a sampled estimate, not a proof); idapbc region draws the full map."
                ),
                "",
            ]
    return out


def _mat_cell(Mx: sp.Matrix) -> str:
    """A small matrix in one table cell: ``[-550, -420; -420, -290]`` (exact entries as ``p/q``)."""
    from ..base.fmt import cell

    return "[" + "; ".join(", ".join(cell(x) for x in Mx.row(i)) for i in range(Mx.shape[0])) + "]"


def _lin_cell(lin: Linearization | None) -> str:
    if lin is None:
        return "-"
    gains = ", ".join(f"{k} = {_f(v)}" for k, v in lin.gains.items())
    return f"**{lin.verdict.value}** (max Re = {_f(lin.max_real_part, 4)}) at {gains}"


def _corrected_bounds_cell(a: CorrectionAnalysis) -> str:
    if a.result is None:
        return "-"
    parts = []
    for g, lo in a.lower().items():
        parts.append(f"no admissible {g}" if lo is None else f"{g} > {_num(lo)}")
    return "; ".join(parts)


def _correction_section(r: CheckResult, a: CorrectionAnalysis) -> list[str]:
    """The paper's design beside the corrected one (docs/method.md, "The exactness correction").

    Its two plots are linked from the entry's "Plots" section, which stays last
    (the job summary is the report cut before it).
    """
    from .render_correction import correction_markdown_lines

    out = ["### Exactness correction: the paper's design and the corrected one", ""]
    if not a.exists:
        out += correction_markdown_lines(a, heading=None)
        return out
    cm = r.matrices
    assert cm is not None
    n, m = cm.G.shape
    tbt_c = a.result.two_by_two if a.result is not None else None
    exact = {g: b.exact for g, b in r.bounds.items() if b.exact and b.exact != "0"}
    paper_bounds = _bounds_text(r) + (" (= " + ", ".join(exact.values()) + ")" if exact else "")
    rows = [
        ("law", "$u$ of (3)", r"$u_C = u - C\,(q - q_d)$"),
        ("C", _mat_cell(sp.zeros(m, n)), _mat_cell(a.correction.C)),
        ("beta", _mat_cell(cm.beta), _mat_cell(a.correction.beta)),
        ("skew part of J", _f(r.eta_skew_norm), _f(a.correction.skew_residual)),
        ("case (14)", ", ".join(r.cases) or "-", ", ".join(c.value for c in tbt_c.cases) if tbt_c is not None else "-"),
        ("rho", _num(r.two_by_two.rho) if r.two_by_two is not None else "-", _num(tbt_c.rho) if tbt_c is not None else "-"),
        ("bound", paper_bounds, _corrected_bounds_cell(a)),
        ("linearization at the probe" if not a.gains_given else "linearization at the given gains",
         _lin_cell(r.linearization), _lin_cell(a.linearization)),
        ("verdict", f"**{r.verdict.value}**", f"**{a.verdict}**"),
    ]
    out += ["| | paper's design | corrected |", "|---|---|---|"]
    out += [f"| {label} | {_cell(p)} | {_cell(c)} |" for label, p, c in rows]
    out += ["", f"Corrected: {a.reason}.", ""]
    out += _details("the corrected design: C, beta_C, Finsler, bound, eigenvalues", correction_markdown_lines(a, heading=None))
    return out


def _verdict_section(r: CheckResult, code: int | None) -> list[str]:
    """The warnings, then the verdict with its reason (and the command's exit code, when given)."""
    out: list[str] = []
    if r.warnings:
        out += ["### Warnings", ""]
        out += [f"- `{w.code}`: {w.message}" for w in r.warnings]
        out.append("")
    shown = "" if code is None else f" (exit code {code})"
    return out + ["### Verdict", "", f"**{r.verdict.value.upper()}**{shown}: {r.reason}", ""]


def check_markdown(r: CheckResult) -> str:
    """One check result as markdown (Jupyter's ``_repr_markdown_``): no system section, no plots.

    A library result has no exit code (the command line's concept): the verdict is shown without one.
    """
    out = [f"## {md_inline(r.system)}", "", f"File: {md_code(r.path)}; n = {r.n}, m = {r.m}.", ""]
    out += _checks_section(r)
    if r.matrices is not None:
        out += _condition_section(r)
        out += _lmi_section(r)
        out += _linearization_section(r)
    if r.correction is not None:
        from .render_correction import correction_markdown_lines

        out += correction_markdown_lines(r.correction)
    out += robustness_markdown(r.robustness)
    out += domain_markdown(r.domain)
    out += _verdict_section(r, None)
    return "\n".join(out).rstrip("\n") + "\n"


def _system_section(s: System) -> list[str]:
    sw = with_annihilator(s)
    q = ", ".join(_tex(x) for x in s.q)
    qd = ", ".join(_tex(v) for v in s.qd)
    out = [f"Coordinates $q = ({q})$, desired equilibrium $q_d = ({qd})$.", ""]
    if s.spec.parameters:
        out += ["| parameter | given | value |", "|---|---|---|"]
        syms = {str(p): p for p in s.params}
        for name, scalar, _ in s.spec.parameters:
            given = s.overrides.get(name, scalar.value if scalar.value is not None else "null")
            val = s.param_values.get(syms[name], syms[name])
            shown = "free" if val == syms[name] else f"${_tex(val)}$"
            mark = " (--set)" if name in s.overrides else ""
            out.append(f"| ${_sym_tex(name)}$ | `{_cell(str(given))}`{mark} | {shown} |")
        out.append("")
    md_label, Md = (r"M_d(q)", s.Md) if s.Md is not None else (r"M_d^{-1}(q)", s.Md_inv)
    out += [f"$$M(q) = {_tex(s.M)}$$", "", f"$$V(q) = {_tex(s.V)}$$", ""]
    gp = f", \\qquad G^{{\\perp}}(q) = {_tex(sw.G_perp)}" if sw.G_perp is not None else ""
    origin = "" if s.G_perp_given else " ($G^{\\perp}$ computed)"
    out += [f"$$G(q) = {_tex(s.G)}{gp}$${origin}", ""]
    if Md is not None:
        out += [f"$${md_label} = {_tex(Md)}$$", ""]
    if s.J2 is not None:
        out += [f"$$J_2(q, p) = {_tex(s.J2)}$$", ""]
    if s.Kv is not None:
        out += [f"$$K_v = {_tex(s.Kv)}$$", ""]
    out += ["Invariants of (6), $V_{dh} = \\sum_i \\frac{k_i}{2} (z_i - z_i^*)^2$:", ""]
    for j, inv in enumerate(s.invariants, start=1):
        out += [f"$$z_{{{j}}}(q) = {_tex(inv.expr)} \\qquad (\\text{{gain }} {_sym_tex(inv.gain)})$$", ""]
    parts = [f"{len(s.spec.parameters)} parameter(s)"] if s.spec.parameters else []
    parts += ["M, V, G" + (", M_d" if s.Md is not None else ", M_d^-1")]
    parts += ["J_2"] if s.J2 is not None else []
    parts += ["K_v"] if s.Kv is not None else []
    parts += [f"{len(s.invariants)} invariant(s)"]
    return ["### System", "", *_details(f"n = {s.n}: " + ", ".join(parts), out)]


def _checks_section(r: CheckResult) -> list[str]:
    table = ["| check | status | detail |", "|---|---|---|"]
    for c in r.checks:
        status = _STATUS.get(c.status, c.status.value)
        table.append(f"| `{c.id}` | {status} | {_cell(c.detail)} |")
    counts: dict[str, int] = {}
    for c in r.checks:
        counts[c.status.value] = counts.get(c.status.value, 0) + 1
    order = ["fail", "undecided", "warn", "skip", "pass"]
    told = ", ".join(f"{counts[k]} {k}" for k in order if k in counts)
    failed = [c.id for c in r.checks if c.status is CheckStatus.FAIL]
    title = f"{len(r.checks)} check(s): {told}" + (f" (failed: {', '.join(failed)})" if failed else "")
    return ["### Model checks", "", *_details(title, table)]


def _condition_section(r: CheckResult) -> list[str]:
    cm = r.matrices
    if cm is None:
        return ["### Condition (8)", "", "Not computed: a model check failed.", ""]
    out = ["### Condition (8) at $q_d$", "", "$\\sum_i k_i \\alpha_i + \\beta > 0$ with", ""]
    mats = [f"\\alpha_{{{_sym_tex(g)}}} = {_tex(cm.alpha[g])}" for g in cm.gains]
    mats.append(f"\\beta = {_tex(cm.beta)}")
    sep = ", \\qquad "
    out += ["$$" + sep.join(mats) + "$$", ""]
    if r.eta_skew_norm is not None:
        out.append(f"- skew part of J: $|S| = |(J - J^T)/2|_F$ = {_f(r.eta_skew_norm)}")
    if r.finsler is not None:
        out.append(f"- Finsler: {r.finsler.detail}")
    tbt = r.two_by_two
    if tbt is not None:
        cases = ", ".join(r.cases) or "undecided"
        out.append(f"- case (14): **{cases}**; rho = {_num(tbt.rho)}; det beta = {_num(tbt.det_beta)}")
        for label, term in tbt.terms:
            out.append(f"- (15) term {label} = {_num(term)}")
    method = {
        "formula-15": "formula (15), cross-checked by the exact null-space / Schur bound",
        "exact": "exact null-space / Schur bound",
        "lmi": "LMI (cvxpy + Clarabel), per-gain infima exact",
        "none": "none",
    }.get(r.method.value, r.method.value)
    out.append(f"- method: {method}")
    out.append("")
    if r.bounds:
        out += ["| gain | admissible | exact |", "|---|---|---|"]
        for g, b in r.bounds.items():
            out.append(f"| ${_sym_tex(g)}$ | {_cell(b.describe(g))} | {b.exact or '-'} |")
        out.append("")
    if r.given_gains is not None:
        ok = {True: "satisfy", False: "violate", None: "are undecided for"}[r.given_ok]
        gains = ", ".join(f"{k} = {_f(v)}" for k, v in r.given_gains.items())
        out += [f"Given gains {gains} {ok} (8): min eig = {_f(r.given_min_eig)}.", ""]
    return out


def _lmi_section(r: CheckResult) -> list[str]:
    lm = r.lmi
    if lm is None:
        if r.matrices is not None and len(r.gains) == 1:
            return ["### LMI", "", "Not solved: one gain, the exact bound applies.", ""]
        return []
    # Solver output: 4 significant digits (the verified figures, not the solver's last digits).
    gains = ", ".join(f"{g} = {_f(k, 4)}" for g, k in zip(r.gains, lm.gains or (), strict=False)) or "-"
    out = [
        "### LMI",
        "",
        "| objective | outcome | solver | status | gains | margin eps | verified min eig |",
        "|---|---|---|---|---|---:|---:|",
        f"| {lm.objective.value} | **{lm.outcome.value}** | {lm.solver} | {lm.status} | {gains}"
        f" | {_f(lm.margin, 3)} | {_f(lm.min_eig_verified, 4)} |",
        "",
    ]
    return out


def _linearization_section(r: CheckResult) -> list[str]:
    lin = r.linearization
    if lin is None:
        return []
    gains = ", ".join(f"{k} = {_f(v)}" for k, v in lin.gains.items())
    kv = "; ".join(", ".join(_f(x) for x in row) for row in lin.Kv)
    out = [
        "### Linearized closed loop at $(q_d, 0)$",
        "",
        f"At {gains}, Kv = [{kv}]: **{lin.verdict.value}** (max Re = {_f(lin.shown(lin.max_real_part))}{lin.zero_note(lambda t: _f(t, 2))};"
        f" signs decided {'exactly' if lin.exact else 'at 50 digits'}).",
        "",
        *_details(f"{len(lin.eigenvalues)} eigenvalues", ["Eigenvalues: " + ", ".join(_eig(complex(lin.shown(z.real), z.imag)) for z in lin.eigenvalues)]),
    ]
    if lin.performance is not None:
        from .figures_text import performance_lines

        out += performance_lines(lin.performance, "- ")
    if lin.modes:
        from .modes_text import modes_lines

        out += ["- " + md_inline(line) for line in modes_lines(lin.modes, "")]
    if lin.performance is not None or lin.modes:
        out.append("")
    if r.scan is not None:
        out += [f"Scan: {r.scan.describe()}", ""]
    return out


# ---------------------------------------------------------------------------
# Figures (numbers for the plots, and the PNGs)
# ---------------------------------------------------------------------------




@dataclass(frozen=True)
class Curve:
    """min eig of ``sum_i k_i alpha_i + beta`` along ``k = x * direction``."""

    x: np.ndarray
    y: np.ndarray
    bound: float | None
    xlabel: str
    direction: dict[str, float]


def min_eig_curve(result: CheckResult, points: int = 400) -> Curve | None:
    """The curve of the min-eig plot: against k (one gain) or along a gain direction.

    With several gains the direction is the LMI's min-gain solution (all ones
    when there is none) and ``x`` scales it; the bound is then the exact
    one-gain bound of the pencil ``x (sum_i d_i alpha_i) + beta``.
    """
    from ..analysis.numeric import exact_bound as exact_bound_stack

    cm = result.matrices
    if cm is None or cm.symbolic:
        return None
    beta = to_numpy(cm.beta)
    if len(cm.gains) == 1:
        g = cm.gains[0]
        direction = {g: 1.0}
        b = result.bounds.get(g)
        bound = b.lower if b is not None else None
        xlabel = f"gain {g}"
    else:
        lm = result.lmi
        if lm is not None and lm.gains is not None and max(lm.gains) > 0:
            top = max(lm.gains)
            direction = {g: float(k) / top for g, k in zip(cm.gains, lm.gains, strict=True)}
            shape = ", ".join(f"{g}:{_f(v, 3)}" for g, v in direction.items())
            xlabel = f"s, the largest gain, along the LMI min-gain direction ({shape})"
        else:
            direction = dict.fromkeys(cm.gains, 1.0)
            xlabel = "s, every gain = s"
        bound = None
    A = sum((direction[g] * to_numpy(cm.alpha[g]) for g in cm.gains), np.zeros_like(beta))
    if bound is None and (len(cm.gains) > 1):
        feas, ks = exact_bound_stack(A[None], beta[None])
        bound = max(float(ks[0]), 0.0) if feas[0] else None
    centre = bound if bound is not None and bound > 0 else 1.0
    x = np.geomspace(centre / 100, centre * 100, points)
    if bound is not None and bound > 0:
        x = np.union1d(x, [bound])
    C = beta[None] + x[:, None, None] * A[None]
    y = np.linalg.eigvalsh((C + np.swapaxes(C, 1, 2)) / 2)[:, 0]
    return Curve(x, y, bound, xlabel, direction)


def corrected_min_eig_curve(result: CheckResult, a: CorrectionAnalysis, points: int = 400) -> tuple[Curve, Curve] | None:
    """The min-eig curves of (8) with beta and with ``beta_C``, on one abscissa.

    docs/method.md, "The exactness correction": the alpha_i do not change,
    so both curves run along the same gain direction as :func:`min_eig_curve`;
    each carries its own exact bound (one gain: check's and the corrected
    ``lower``; several: the one-gain bound of the pencil along the direction).
    The abscissa spans both bounds.  None without a correction or matrices.
    """
    from ..analysis.numeric import exact_bound as exact_bound_batch

    paper = min_eig_curve(result, points)
    cm = result.matrices
    if paper is None or cm is None or not a.exists:
        return None
    beta0 = to_numpy(cm.beta)
    betaC = to_numpy(a.correction.beta)
    A = sum((paper.direction[g] * to_numpy(cm.alpha[g]) for g in cm.gains), np.zeros_like(beta0))
    feas, ks = exact_bound_batch(A[None], betaC[None])
    boundC = max(float(ks[0]), 0.0) if feas[0] else None
    bounds = [b for b in (paper.bound, boundC) if b is not None and b > 0]
    lo, hi = (min(bounds) / 100, max(bounds) * 100) if bounds else (1e-2, 1e2)
    x = np.union1d(np.geomspace(lo, hi, points), bounds)

    def y(beta: np.ndarray) -> np.ndarray:
        Cx = beta[None] + x[:, None, None] * A[None]
        return np.asarray(np.linalg.eigvalsh((Cx + np.swapaxes(Cx, 1, 2)) / 2)[:, 0])

    return (
        Curve(x, y(beta0), paper.bound, paper.xlabel, paper.direction),
        Curve(x, y(betaC), boundC, paper.xlabel, paper.direction),
    )


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plots_available() -> bool:
    """Whether matplotlib (the ``plot`` extra) is importable."""
    return importlib.util.find_spec("matplotlib") is not None


def make_images(entry: ReportEntry, directory: Path, stem: str, number: int, t_sim: float | None = None) -> dict[str, str]:
    """Save the PNGs of one entry beside the report; return the links by kind.

    Files are ``{stem}-{number}-{system}-min-eig.png`` and
    ``{stem}-{number}-{system}-simulation.png`` (and the correction's, and for a
    2-DOF design ``{stem}-{number}-{system}-region.png``); a plot that cannot be made
    (no matrices, no gains to simulate) is left out.  ``t_sim`` None: each
    simulation's horizon follows its decay rate (:func:`simulation_horizon`).
    """
    r, s = entry.result, entry.system
    if r is None or s is None or not plots_available():
        return {}
    base = f"{stem}-{number}-{_slug(r.system)}"
    links: dict[str, str] = {}
    curve = min_eig_curve(r)
    if curve is not None:
        name = f"{base}-min-eig.png"
        _plot_curve(curve, r, directory / name)
        links["min_eig"] = name
    gains = r.given_gains if r.given_gains is not None else (r.linearization.gains if r.linearization else None)
    if gains and not s.free:
        name = f"{base}-simulation.png"
        if _plot_simulation(s, gains, simulation_horizon(_simulated_lin(r), t_sim)[0], directory / name):
            links["simulation"] = name
    a = entry.correction
    if a is not None and a.exists:
        curves = corrected_min_eig_curve(r, a)
        if curves is not None:
            name = f"{base}-correction-min-eig.png"
            _plot_corrected_curves(curves, r, directory / name)
            links["correction_min_eig"] = name
        if a.gains and not s.free:
            name = f"{base}-correction-simulation.png"
            if _plot_corrected_simulation(s, a, simulation_horizon(a.linearization, t_sim)[0], directory / name):
                links["correction_simulation"] = name
    if s.n == 2 and not s.free:
        name = f"{base}-region.png"
        if _plot_region(entry, directory / name):
            links["region"] = name
    return links


def _plot_region(entry: ReportEntry, path: Path) -> bool:
    """The coarse region map of :func:`_region_law`'s law (``idapbc region``'s library function)."""
    from ..analysis.region import default_axes, linearization, region_map
    from .render_region import region_png

    s = entry.system
    assert s is not None
    _, gains, corrected = _region_law(entry)
    if not gains:
        return False
    corr = entry.correction.correction if corrected and entry.correction is not None else None
    try:
        from ..analysis.simulate import compile_field

        field = compile_field(s, gains, correction=None if corr is None else corr.C_float())
        A = linearization(s, gains, None, corr)
    except IdapbcError:
        return False
    names = [str(x) for x in s.q]
    res = region_map(
        field, A, file=entry.path, system=s.name, coordinates=names, gains=gains,
        axes=default_axes(names, s.qd_floats(), REGION_POINTS), lyapunov_samples=REGION_SAMPLES,
    )  # fmt: skip
    region_png(res, path)
    return True


def _plot_corrected_curves(curves: tuple[Curve, Curve], r: CheckResult, path: Path) -> None:
    plt = _pyplot()
    paper, corr = curves
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.semilogx(paper.x, paper.y, color="C0", label="with beta (paper's law)")
    ax.semilogx(corr.x, corr.y, color="C1", label="with beta_C (corrected law)")
    ax.axhline(0.0, color="0.5", lw=0.8)
    if paper.bound is not None and paper.bound > 0:
        ax.axvline(paper.bound, color="C0", ls="--", label=f"bound {_f(paper.bound)}")
    if corr.bound is not None and corr.bound > 0:
        ax.axvline(corr.bound, color="C1", ls="--", label=f"corrected bound {_f(corr.bound)}")
    finite = np.abs(np.concatenate([paper.y, corr.y]))
    finite = finite[np.isfinite(finite)]
    if finite.size and float(np.max(finite)) > 0:
        thresh = max(float(np.max(finite)) * 1e-3, 1e-300)
        ax.set_yscale("symlog", linthresh=10.0 ** math.ceil(math.log10(thresh)))
    _save_eig_plot(plt, fig, ax, paper.xlabel, f"{r.system}: condition (8), paper's design and the corrected one", path)


def _plot_corrected_simulation(s: System, a: CorrectionAnalysis, t_sim: float, path: Path) -> bool:
    """Both laws at the corrected design's gains, from q_d + 0.02 (docs/method.md, "The exactness correction")."""
    from ..analysis.simulate import compile_field, simulate

    assert a.gains is not None
    qd = [float(sp.N(v.xreplace(s.param_values), 30)) for v in s.qd]
    runs = []
    try:
        for C in (None, a.correction.C_float()):
            fld = compile_field(s, a.gains, correction=C)
            res, T, X, _ = simulate(fld, [v + 0.02 for v in qd], [0.0] * s.n, t_sim, samples=SIM_SAMPLES, gains=a.gains)
            runs.append((res, T, X))
    except IdapbcError:
        return False
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    names = [str(x) for x in s.q]
    for ax, (res, T, X), label in zip(axes, runs, ("paper's law u", "corrected law u_C = u - C (q - q_d)"), strict=True):
        for i, nm in enumerate(names):
            ax.plot(T, X[:, i] - qd[i], label=f"{nm} - {nm}_d")
        title = label + (f" (blew up at t = {_f(res.blew_up_at, 4)} s)" if res.blew_up_at is not None else "")
        ax.set_title(title, fontsize="medium")
        ax.set_ylabel("q - q_d")
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    gains = ", ".join(f"{k} = {_f(v)}" for k, v in a.gains.items())
    fig.suptitle(f"{s.name}: both laws at {gains}, from q_d + 0.02")
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)
    return True


def _plot_curve(curve: Curve, r: CheckResult, path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.semilogx(curve.x, curve.y, color="C0", label="min eig of sum k_i alpha_i + beta")
    ax.axhline(0.0, color="0.5", lw=0.8)
    if curve.bound is not None and curve.bound > 0:
        ax.axvline(curve.bound, color="C3", ls="--", label=f"bound {_f(curve.bound)}")
    lin = r.linearization
    if lin is not None and len(curve.direction) == 1:
        g = next(iter(curve.direction))
        if g in lin.gains:
            ax.axvline(lin.gains[g], color="C2", ls=":", label=f"probe ({lin.verdict.value})")
    finite = np.abs(curve.y[np.isfinite(curve.y)])
    if finite.size and float(np.max(finite)) > 0:
        # symlog keeps the zero crossing visible when min eig saturates (rank-one alpha).
        thresh = max(float(np.max(finite)) * 1e-3, abs(float(curve.y[-1])) / 10, 1e-300)
        ax.set_yscale("symlog", linthresh=10.0 ** math.ceil(math.log10(thresh)))
    _save_eig_plot(plt, fig, ax, curve.xlabel, f"{r.system}: condition (8)", path)


def _save_eig_plot(plt: Any, fig: Any, ax: Any, xlabel: str, title: str, path: Path) -> None:
    """Label a min-eig-of-(8) plot and save it (deterministic PNG: no software stamp)."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("min eig of (8)")
    ax.set_title(title)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    plt.close(fig)


def _plot_simulation(s: System, gains: Mapping[str, float], t_sim: float, path: Path) -> bool:
    from ..analysis.simulate import compile_field, plot, simulate

    try:
        fld = compile_field(s, gains)
    except IdapbcError:
        return False
    qd = list(s.qd_floats())
    res, T, X, U = simulate(fld, [v + 0.02 for v in qd], [0.0] * s.n, t_sim, samples=SIM_SAMPLES, gains=gains)
    title = f"{s.name}: " + ", ".join(f"{k} = {_f(v)}" for k, v in gains.items())
    if res.blew_up_at is not None:
        title += f" (blew up at t = {_f(res.blew_up_at, 4)} s)"
    plot(path, [str(x) for x in s.q], T, X, U, title)
    return True


# ---------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------


def report_correction(system: System, result: CheckResult, options: CheckOptions | None = None) -> CorrectionAnalysis | None:
    """:func:`idapbc_cli.analysis.check.analyse` of a checked system, forced; None when it does not apply.

    It does not apply without numeric condition matrices (a failed model
    check, free parameters) or when the correction cannot be formed (an
    :class:`~idapbc_cli.base.errors.IdapbcError`, e.g. an invalid explicit C,
    which ``check`` reports itself).  The corrected design is judged at the
    given gains when there are some, else at its probe.
    """
    if result.correction is not None:  # check --correct judged it already: the same result
        return result.correction
    cm = result.matrices
    if cm is None or cm.symbolic or system.free:
        return None
    try:
        return analyse(system, cm, gains=result.given_gains, options=options, force=True)
    except IdapbcError:
        return None


def make_report(
    paths: Sequence[Path], output: Path | None, opts: ReportOptions, *, exit_code: Callable[[object], int]
) -> BuiltReport:
    """Check each file, make the plots beside ``output`` and render the report.

    A file that cannot be read becomes an entry with its error; the others are
    checked as ``idapbc check`` does.  ``exit_code`` maps a result or an error to
    the command's exit code (:func:`idapbc_cli.output.exit_codes.exit_code`), kept in each entry.
    """
    entries: list[ReportEntry] = []
    for p in paths:
        try:
            system = with_damping(load_system(p, opts.set), opts.kv)
            result = check_system(system, CheckOptions(set=opts.set, gains=opts.gains, thresholds=opts.thresholds))
        except IdapbcError as exc:
            text = "\n".join(pr.format() for pr in exc.problems)
            entries.append(ReportEntry(display_path(p), None, None, text, exit_code=exit_code(exc)))
            continue
        corr = report_correction(system, result, CheckOptions(thresholds=opts.thresholds))
        entries.append(ReportEntry(display_path(p), system, result, correction=corr, exit_code=exit_code(result)))
    images: dict[str, dict[str, str]] = {}
    written: list[Path] = []
    if opts.plots and output is not None and plots_available():
        directory = output.parent if str(output.parent) else Path(".")
        for k, e in enumerate(entries, start=1):
            links = make_images(e, directory, output.stem, k, opts.t_sim)
            if links:
                images[e.path] = links
                written += [directory / v for v in links.values()]
    return BuiltReport(render_report(entries, images=images, t_sim=opts.t_sim), tuple(entries), tuple(written))


# ---------------------------------------------------------------------------
# GitHub's job summary
# ---------------------------------------------------------------------------

#: GitHub shows at most 1 MiB of summary per step.
STEP_SUMMARY_LIMIT = 1024 * 1024


def step_summary_path(environ: Mapping[str, str] | None = None) -> Path | None:
    """The job summary file GitHub Actions names in ``GITHUB_STEP_SUMMARY`` (None when unset or empty)."""
    value = (os.environ if environ is None else environ).get("GITHUB_STEP_SUMMARY", "")
    return Path(value) if value else None


def append_step_summary(path: Path, text: str) -> str | None:
    """Append ``text`` to the job summary file ``path``.

    Returns
    -------
    str or None
        A warning when the text is over GitHub's 1 MiB limit per step (it is
        appended all the same), else None.

    Raises
    ------
    UsageError
        When the file cannot be opened for appending.
    """
    from ..base.errors import UsageError

    try:
        with path.open("a", encoding="utf-8", newline="") as fh:
            fh.write(text if text.endswith("\n") else text + "\n")
    except OSError as exc:
        raise UsageError(f"--github: cannot append to GITHUB_STEP_SUMMARY={path}: {exc.strerror}") from None
    size = len(text.encode("utf-8"))
    if size > STEP_SUMMARY_LIMIT:
        return f"--github: the report is {size} bytes; GitHub shows at most {STEP_SUMMARY_LIMIT} per step"
    return None


present.markdown.register(CheckResult)(check_markdown)  # str(result) / Jupyter (idapbc_cli.base.present)
