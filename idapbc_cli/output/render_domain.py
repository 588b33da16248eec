"""Text and markdown of the law's domain (:mod:`idapbc_cli.analysis.domain`): pure functions."""

from __future__ import annotations

from ..analysis.domain import AxisDomain, Bound, BoxStatus, LawDomain, bound_text, box_text
from ..base.fmt import fmt_num, md_cell, md_text

__all__ = ["TITLE", "domain_lines", "domain_markdown", "edge_text"]

TITLE = "The law's domain: the box around q_d in which it is defined (docs/method.md, \"The law's domain\")"
NOT_A_PROOF = "from scans along each axis and a sample of the box: off-axis singularities between the samples are not excluded"


def edge_text(b: Bound, d: LawDomain, a: AxisDomain) -> str:
    """``pi/2 (1.5708): sec pole of z_1: cos(q2) = 0 (+4 more)``, or ``none within +-6.283``."""
    if not b.found:
        return f"none within q_d +- {fmt_num(d.scan_range, 4)}"
    why = b.reasons[0].describe if b.reasons else "?"
    more = f" (+{len(b.reasons) - 1} more)" if len(b.reasons) > 1 else ""
    only = "; the law is defined there, but M_d is not positive definite beyond" if b.validity_only else ""
    return f"{bound_text(b, 1.0, a.qd)}: {why}{more}{only}"


def _status(d: LawDomain) -> str:
    if d.box_status is BoxStatus.CLEAN:
        return f"box sampled at {d.box_samples} points (corners, faces, interior): clean"
    at = ", ".join(fmt_num(v) for v in d.off_axis or ())
    how = (
        f"shrunk about q_d by {fmt_num(d.box_scale, 4)}" if d.box_status is BoxStatus.SHRUNK
        else "still not clean after shrinking: treat the box as unknown"
    )  # fmt: skip
    return f"box sampled at {d.box_samples} points: off the axes at q = ({at}) {d.off_axis_reason}; {how}"


def domain_lines(d: LawDomain) -> list[str]:
    """The section of check's text (title first)."""
    out = [TITLE, f"  box: {box_text(d)}"]
    if not d.bounded and d.box_status is BoxStatus.CLEAN and not d.at_qd:
        return [*out, f"  ({NOT_A_PROOF})"]
    for a in d.axes:
        if a.lo.found or a.hi.found:
            out.append(f"  {a.coordinate} below q_d: {edge_text(a.lo, d, a)}")
            out.append(f"  {a.coordinate} above q_d: {edge_text(a.hi, d, a)}")
    free = [a.coordinate for a in d.axes if not (a.lo.found or a.hi.found)]
    if free:
        out.append(f"  no edge within q_d +- {fmt_num(d.scan_range, 4)}: {', '.join(free)}")
    out += [f"  {_status(d)}", f"  ({NOT_A_PROOF})"]
    for r in d.at_qd:
        out.append(f"  singular at q_d itself (a removable singularity of the printed law): {r.describe}")
    return out


def domain_markdown(d: LawDomain | None) -> list[str]:
    """The report's section (markdown lines; empty without a domain)."""
    if d is None:
        return []
    out = ["### The law's domain", "", f"Box around q_d: {md_text(box_text(d))}.", ""]
    rows = [a for a in d.axes if a.lo.found or a.hi.found]
    if rows:
        out += ["| coordinate | below q_d | above q_d |", "|---|---|---|"]
        for a in rows:
            out.append(f"| {md_cell(a.coordinate)} | {md_cell(edge_text(a.lo, d, a))} | {md_cell(edge_text(a.hi, d, a))} |")
        out.append("")
    status = _status(d)
    out += [md_text(status[:1].upper() + status[1:] + "; " + NOT_A_PROOF) + ".", ""]
    for r in d.at_qd:
        out += [md_text(f"Singular at q_d itself: {r.describe}."), ""]
    return out
