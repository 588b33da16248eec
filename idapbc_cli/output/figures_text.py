"""Text of a linearization's closed-loop figures and equivalent linear feedback (pure functions).

One rendering for check's text, the correction's lines, the report and Jupyter
(docs/method.md, "Closed-loop figures"); the figures are
:class:`idapbc_cli.analysis.performance.Performance`'s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..analysis.performance import fmt_duration
from ..base.fmt import num

__all__ = ["effort_text", "feedback_text", "performance_lines"]


def _row_text(row: Sequence[float]) -> str:
    return "[" + ", ".join(num(x, 4) for x in row) + "]"


def feedback_text(K: Sequence[Sequence[float]]) -> str:
    """``[-214.5, -195.8, -4.5, -2.5]`` (one row) or ``[[...], [...]]`` (4 significant digits)."""
    rows = [_row_text(r) for r in K]
    return rows[0] if len(rows) == 1 else "[" + ", ".join(rows) + "]"


def effort_text(eff: Any) -> str:
    """``574.2 per rad of q1, 339.9 per rad of q2`` (one input) or ``[9.62, 0] per unit of q1, ...``.

    The peak |u - u*| per unit initial offset of each coordinate
    (:class:`idapbc_cli.analysis.effort.Effort`), with the file's units where it states them.
    """
    return ", ".join(eff.phrases())


def performance_lines(perf: Any, lead: str = "  ") -> list[str]:
    """The figures of a linearization (:class:`idapbc_cli.analysis.performance.Performance`), one string per line.

    ``sigma``, time constant, 2% settling, zeta_min and its mode, the plant's time scale,
    and the equivalent linear feedback K in (q, qdot) and (q, p) coordinates.
    """
    src = "open loop" if perf.time_scale_source == "open-loop" else "closed loop: the open loop has no nonzero eigenvalue"
    fb = perf.feedback
    eff = getattr(perf, "effort", None)
    lines = [
        f"{lead}figures: sigma = {num(perf.sigma, 4)} 1/s, time constant {fmt_duration(perf.time_constant)},"
        f" 2% settling {fmt_duration(perf.settling)}; zeta_min = {num(perf.zeta_min, 3)}"
        f" (mode at {num(perf.omega_at_zeta_min, 4)} rad/s); plant time scale {fmt_duration(perf.plant_time_scale)} ({src})",
        f"{lead}K (u ~ u* - K dx): {feedback_text(fb.K_qqdot)} on (q, qdot), |K| = {num(fb.norm, 4)};"
        f" {feedback_text(fb.K_qp)} on (q, p)",
    ]
    if eff is not None:
        lines.append(
            f"{lead}effort: peak |u - u*| per initial offset: {effort_text(eff)}"
            f" (linearized loop from rest, over {fmt_duration(eff.horizon)})"
        )
    return lines
