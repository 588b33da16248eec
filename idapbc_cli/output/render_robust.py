"""Text and markdown of a design's robustness (:mod:`idapbc_cli.analysis.robust`): pure functions."""

from __future__ import annotations

import math

from ..analysis.robust import (
    GAIN_SEARCH_HI,
    PARAM_SEARCH,
    SOBOL_SEED,
    BoxResult,
    Margins,
    Robustness,
)
from ..base.fmt import fmt_num, md_cell, md_text

__all__ = ["gain_cell", "param_cell", "robust_verdict_line", "robustness_lines", "robustness_markdown", "shown"]

TITLE = "Robustness: the nominal law on a perturbed plant (docs/method.md, \"Robustness\")"
NOT_A_PROOF = "sampled at the vertices and a scrambled Sobol interior: sampling is not a proof"


def _pct(x: float | None) -> str:
    if x is None:
        return f"none within ±{PARAM_SEARCH:.0%}"
    return f"{x:+.4g}" if abs(x) >= 10 else f"{x * 100:+.3g}%"


def _gain_interval(m: Margins) -> str:
    hi = f" < {fmt_num(m.gain_hi, 6)}" if m.gain_hi is not None else f" (up to {fmt_num(GAIN_SEARCH_HI)}, the end of the search)"
    rel = m.gain_margin
    return f"hurwitz for {fmt_num(m.gain_lo, 6)} < gain{hi}; margin {rel * 100:.3g}%" if rel < 10 else f"hurwitz for {fmt_num(m.gain_lo, 6)} < gain{hi}"


def _where(at: dict[str, float]) -> str:
    return ", ".join(f"{k} = {fmt_num(v, 6)}" for k, v in at.items())


def _box_line(b: BoxResult) -> str:
    worst = "no equilibrium near q_d" if not math.isfinite(b.worst_max_re) else f"worst max Re {fmt_num(b.worst_max_re, 4)}"
    if b.points == 1:
        state = "hurwitz" if b.hurwitz_points else "not hurwitz"
        return f"  box {'; '.join(b.box)}: one point (every range one value), {state}; {worst} at {_where(b.worst_at)}"
    return (
        f"  box {'; '.join(b.box)}: {b.points} points ({b.vertices} vertices + {b.points - b.vertices}"
        f" Sobol, seed {SOBOL_SEED}), {b.hurwitz_points} hurwitz; {worst} at {_where(b.worst_at)}"
    )


def shown(r: Robustness | None) -> bool:
    """Whether the text and markdown show a section: margins or a box (JSON always has the object)."""
    return r is not None and (r.margins is not None or r.box is not None or bool(r.requested))


def robustness_lines(r: Robustness) -> list[str]:
    """The section of check's text: margins table, box, equilibrium offset (title first)."""
    out = [TITLE]
    m = r.margins
    if m is not None:
        out.append(f"  actuator gain (all inputs): {_gain_interval(m)}")
        if m.params:
            w = max(len("parameter"), *(len(p.name) for p in m.params))
            out.append(f"  {'parameter':<{w}}  {'nominal':>10}  {'first unstable below':>22}  {'above':>22}")
            for p in m.params:
                out.append(f"  {p.name:<{w}}  {fmt_num(p.nominal, 6):>10}  {_pct(p.down):>22}  {_pct(p.up):>22}")
    elif r.note:
        out.append(f"  margins: {r.note}")
    b = r.box
    if b is None and r.requested and r.margins is None:
        out.append(f"  box {'; '.join(r.requested)}: not evaluated")
    if b is not None:
        out.append(_box_line(b))
        if b.no_equilibrium:
            out.append(f"  no equilibrium found near q_d (Newton from q_d) at {b.no_equilibrium} points")
        if b.max_offset > 0:
            out.append(f"  the equilibrium moves off q_d: |q* - q_d| up to {fmt_num(b.max_offset, 4)} (at {_where(b.offset_at)}); linearized there")
    return out


def gain_cell(r: Robustness | None) -> str:
    """systems/README.md's cell: the actuator-gain interval and its margin (``-`` without margins)."""
    if r is None or r.margins is None:
        return "- (not hurwitz)" if r is not None and r.note is not None else "-"
    m = r.margins
    hi = f" < {fmt_num(m.gain_hi, 4)}" if m.gain_hi is not None else ""
    return f"{fmt_num(m.gain_lo, 4)} < gain{hi} ({m.gain_margin * 100:.3g}%)"


def param_cell(r: Robustness | None) -> str:
    """systems/README.md's cell: the parameter with the smallest margin, signed (``-`` without margins)."""
    if r is None or r.margins is None:
        return "-"
    p = r.margins.smallest_param
    if p is None:
        return f"none within ±{PARAM_SEARCH:.0%}"
    side = p.down if p.down is not None and abs(p.down) == p.smallest else p.up
    return f"{p.name} {_pct(side)}"


def robust_verdict_line(r: Robustness | None) -> str | None:
    """``robust: pass|fail ...`` beside the nominal verdict (None without a box)."""
    if r is None or r.box is None:
        return None
    b = r.box
    if b.passed and b.points == 1:
        return f"robust: pass  (the one perturbed plant is hurwitz, max Re {fmt_num(b.worst_max_re, 4)})"
    if b.points == 1:
        worst1 = "no equilibrium near q_d" if not math.isfinite(b.worst_max_re) else f"max Re {fmt_num(b.worst_max_re, 4)}"
        return f"robust: fail  (the one perturbed plant is not hurwitz: {worst1} at {_where(b.worst_at)})"
    if b.passed:
        return f"robust: pass  (all {b.points} points hurwitz, worst max Re {fmt_num(b.worst_max_re, 4)}; {NOT_A_PROOF})"
    worst = "no equilibrium" if not math.isfinite(b.worst_max_re) else f"max Re {fmt_num(b.worst_max_re, 4)}"
    return f"robust: fail  ({b.points - b.hurwitz_points} of {b.points} points not hurwitz; worst {worst} at {_where(b.worst_at)})"


def robustness_markdown(r: Robustness | None) -> list[str]:
    """The report's section (markdown lines; empty when there is nothing to show)."""
    if r is None or not shown(r):
        return []
    out = ["### Robustness", ""]
    m = r.margins
    if m is not None:
        out.append(f"Actuator gain (all inputs): {_gain_interval(m)}.")
        out.append("")
        if m.params:
            out += ["| parameter | nominal | first unstable below | above |", "|---|---|---|---|"]
            for p in m.params:
                out.append(f"| {md_cell(p.name)} | {fmt_num(p.nominal, 6)} | {_pct(p.down)} | {_pct(p.up)} |")
            out.append("")
        if m.fragile:
            out.append(f"**fragile** (margin below {m.threshold:.0%}): {md_text(', '.join(m.fragile))}.")
            out.append("")
    elif r.note:
        out += [f"Margins: {md_text(r.note)}.", ""]
    line = robust_verdict_line(r)
    if line is not None and r.box is not None:
        out += [md_text(_box_line(r.box).strip()) + ".", "", f"**{md_text(line)}**", ""]
    return out
