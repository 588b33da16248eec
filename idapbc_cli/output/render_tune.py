"""Rendering of ``idapbc tune`` results: pure functions of a :class:`~idapbc_cli.design.tune.TuneResult`.

The text report (``str(result)``, the command's output) and the markdown Jupyter
shows; the JSON document is :meth:`TuneResult.as_dict`.  The time taken is
printed, never used in a decision.
"""

from __future__ import annotations

import math

from ..base import present
from ..base.fmt import fmt_compact
from ..design.tune import TuneDesign, TuneResult

__all__ = ["tune_markdown", "tune_text"]


def _f(x: float | None, digits: int = 4) -> str:
    if x is None or not math.isfinite(x):
        return "-" if x is None or math.isnan(x) else ("inf" if x > 0 else "-inf")
    return fmt_compact(x + 0.0, digits)  # -0.0 prints as 0


def _duration(t: float) -> str:
    if not math.isfinite(t):
        return "inf"
    if t >= 3600:
        return f"{_f(t, 4)} s ({_f(t / 3600, 3)} h)"
    return f"{_f(t, 4)} s"


def _matrix(rows: tuple[tuple[float, ...], ...]) -> str:
    return "[" + ", ".join("[" + ", ".join(_f(v, 6) for v in row) + "]" for row in rows) + "]"


def _design_lines(d: TuneDesign) -> list[tuple[str, str]]:
    rows = [
        ("gains", ", ".join(f"{g} = {_f(v, 6)}" for g, v in d.gains.items())),
        ("Kv", _matrix(d.Kv)),
    ]
    if d.C is not None:
        rows.append(("C", _matrix(d.C)))
    if d.params:
        rows.append(("parameters", ", ".join(f"{k} = {_f(v, 6)}" for k, v in d.params.items())))
    rows += [
        ("decay rate sigma", _f(d.sigma)),
        ("time constant 1/sigma", _duration(d.time_constant)),
        ("2% settling 4/sigma", _duration(d.settling)),
        ("zeta_min", f"{_f(d.zeta_min)} (at |lambda| = {_f(d.omega_at_zeta_min)})"),
    ]
    if d.K_norm is not None:
        rows.append(("|K| on (q, qdot)", _f(d.K_norm)))
    rows.append(("peak |u - u*|/offset", "-" if d.effort is None else _f(d.effort)))
    return rows


def _table(r: TuneResult) -> list[str]:
    start = dict(_design_lines(r.start)) if r.start is not None else {}
    tuned = dict(_design_lines(r.tuned)) if r.tuned is not None else {}
    keys = list(dict.fromkeys([*start, *tuned]))
    w = max(len(k) for k in keys) if keys else 0
    out = []
    for k in keys:
        out.append(f"  {k:<{w}}  start: {start.get(k, '-')}")
        out.append(f"  {'':<{w}}  tuned: {tuned.get(k, '-')}")
    return out


def tune_text(r: TuneResult) -> str:
    """The text report of a tuning run."""
    law = "corrected law u - C (q - q_d)" if r.corrected else "the paper's law (3)"
    head = [
        f"{r.path}: {r.system}: tune ({r.objective.value}) of {law}",
        f"  variables: {', '.join(r.variables)}; Kv {r.kv_form.value}"
        + ("; free correction" if r.free_correction else ""),
        "  bounds: " + "; ".join(f"{k} in [{_f(a, 6)}, {_f(b, 6)}]" for k, (a, b) in r.bounds.items())
        + ("" if r.effort_max is None else f"; effort <= {_f(r.effort_max, 6)}"),
    ]
    lines = head + _table(r)
    lines.append(
        f"  evaluations: {r.evaluations} ({r.global_evaluations} global, {r.local_evaluations} local);"
        f" time {r.seconds:.2f} s (local optimum of a nonsmooth function)"
    )
    if r.verdict is not None:
        mre = "" if r.max_re is None else f" (max Re = {_f(r.max_re, 6)})"
        lines.append(f"  check on the tuned file: {r.verdict} ({r.reason}){mre}{_effort_check(r)}")
    lines += _robust_lines(r)
    lines.append(f"{r.status.value}: {r.message}")
    return "\n".join(lines) + "\n"


def _effort_check(r: TuneResult) -> str:
    """check's own effort figure on the written file against the bound (empty without a bound)."""
    if r.effort_max is None or r.verdict is None:
        return ""
    if r.check_effort is None:
        return f"; effort: no figure, bound {_f(r.effort_max, 6)} not confirmed"
    held = r.check_effort <= r.effort_max
    return f"; effort {_f(r.check_effort, 6)} {'<=' if held else '>'} {_f(r.effort_max, 6)}: bound {'held' if held else 'broken'}"


def _robust_lines(r: TuneResult) -> list[str]:
    """The worst case over the box beside the nominal decay rate (robust tune only)."""
    b = r.robust
    if b is None:
        return []
    what = "tuned design" if r.tuned is not None else "best design (not written)"
    out = [f"  robust objective: worst decay rate over {b.points} box points ({b.vertices} vertices and"
           f" {b.points - b.vertices} Sobol points; sampling is not a proof): {', '.join(b.box)}"]
    if b.design is not None and r.tuned is None:
        d = b.design
        out.append(f"  {what}: " + ", ".join(f"{g} = {_f(v, 6)}" for g, v in d.gains.items())
                   + f"; Kv {_matrix(d.Kv)}")
    start = "" if b.start_worst_sigma is None else f"; start: worst {_f(b.start_worst_sigma)}"
    out.append(f"  {what}: worst-case sigma {_f(b.worst_sigma)} (max Re {_f(b.worst_max_re, 6)}),"
               f" nominal sigma {_f(b.nominal_sigma)}{start}")
    out.append("  worst at: " + ", ".join(f"{k} = {_f(v, 6)}" for k, v in b.worst_at.items()))
    if b.check_verdict is not None:
        out.append(f"  check --perturb on the design: robust {b.check_verdict}"
                   f" (worst max Re = {_f(b.check_worst_max_re, 6)})")
    return out


def tune_markdown(r: TuneResult) -> str:
    """Markdown for Jupyter: the two designs side by side."""
    from ..base.fmt import md_code, md_inline

    start = dict(_design_lines(r.start)) if r.start is not None else {}
    tuned = dict(_design_lines(r.tuned)) if r.tuned is not None else {}
    keys = list(dict.fromkeys([*start, *tuned]))
    out = [f"## tune: {md_inline(r.system)}", "", f"File: {md_code(r.path)}; objective {r.objective.value}.", "",
           "| | start | tuned |", "|---|---|---|"]
    out += [f"| {md_inline(k)} | {md_inline(start.get(k, '-'))} | {md_inline(tuned.get(k, '-'))} |" for k in keys]
    out += ["", *(f"{md_inline(line.strip())}  " for line in _robust_lines(r))] if r.robust is not None else []
    out += ["", f"Evaluations: {r.evaluations}; time {r.seconds:.2f} s.", "",
            f"**{r.status.value}**: {md_inline(r.message)}", ""]
    return "\n".join(out)


present.text.register(TuneResult)(tune_text)  # str(result) / Jupyter (idapbc_cli.base.present)
present.markdown.register(TuneResult)(tune_markdown)
