"""Rendering of the API's interop results and of the named marginal modes (pure functions).

* the text and Jupyter markdown of ``ip.linearize``'s
  :class:`~idapbc_cli.analysis.linear.LinearModel`, ``ip.simulate``'s
  :class:`~idapbc_cli.design.runs.Simulation` and ``ip.region``'s
  :class:`~idapbc_cli.analysis.region.RegionResult` (registered with
  :mod:`idapbc_cli.base.present` on import).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..analysis.linear import LinearModel
from ..analysis.region import RegionResult
from ..base import present
from ..base.fmt import md_code, md_inline, num
from ..design.runs import Simulation
from .modes_text import modes_lines

__all__ = ["linear_markdown", "linear_text", "region_markdown", "simulation_markdown", "simulation_text"]


def _matrix(A: np.ndarray) -> list[str]:
    return ["[" + ", ".join(num(float(x), 4) for x in row) + "]" for row in np.atleast_2d(A)]


def linear_text(r: LinearModel) -> str:
    """The text of a linear model: where it was taken, its verdict, the matrices in (q - q_d, qdot)."""
    gains = ", ".join(f"{k} = {num(v)}" for k, v in r.gains.items())
    lines = [
        f"{r.system}  ({r.path})  linearized at (q_d, 0), state x = {r.state_order} = ({', '.join(r.states)})",
        f"  at {gains}, Kv = {[list(row) for row in r.Kv]}" + (", corrected: u - C (q - q_d)" if r.corrected else ""),
        f"  A_cl: {r.verdict} (max Re = {num(r.max_real_part, 4)}); |A_cl - (A_open - B K)| = {num(r.residual, 2)} |A_cl|",
    ]
    lines += modes_lines(r.modes)
    for name, X in (("A_cl", r.A_cl), ("A_open", r.A_open), ("B", r.B), ("K", r.K)):
        rows = _matrix(X)
        lines.append(f"  {name} = {rows[0]}")
        lines += [f"  {' ' * len(name)}   {row}" for row in rows[1:]]
    return "\n".join(lines) + "\n"


def linear_markdown(r: LinearModel) -> str:
    """Markdown for Jupyter: the summary and K."""
    gains = ", ".join(f"{k} = {num(v)}" for k, v in r.gains.items())
    out = [
        f"## linearize: {md_inline(r.system)}", "",
        f"File: {md_code(r.path)}; state x = {md_code(r.state_order)} = {md_code(', '.join(r.states))}.", "",
        f"At {md_inline(gains)}, Kv = {md_code(str([list(row) for row in r.Kv]))}"
        + (", corrected law" if r.corrected else "") + f": **{r.verdict}** (max Re = {num(r.max_real_part, 4)}).", "",
        f"K (u ~ u* - K x): {md_code('; '.join(_matrix(r.K)))}", "",
    ]
    out += [f"* {md_inline(line.strip())}" for line in modes_lines(r.modes)]
    return "\n".join(out) + "\n"


def simulation_text(r: Simulation, csv_path: Any = None, plot_path: Any = None) -> str:
    """``idapbc simulate``'s text of the run (with the corrected law's line when corrected)."""
    from .render import simulate_text

    return simulate_text(r.system, r.result, list(r.coordinates), csv_path, plot_path, r.correction).rstrip("\n")


def simulation_markdown(r: Simulation) -> str:
    """Markdown for Jupyter: the text in a code block."""
    return "```text\n" + simulation_text(r) + "\n```\n"


def region_markdown(r: RegionResult) -> str:
    """Markdown for Jupyter: ``idapbc region``'s text in a code block."""
    from .render_region import region_text

    return "```text\n" + region_text(r) + "\n```\n"


def _region_text(r: RegionResult) -> str:
    from .render_region import region_text

    return region_text(r)


present.text.register(LinearModel)(linear_text)  # str(result) / Jupyter (idapbc_cli.base.present)
present.markdown.register(LinearModel)(linear_markdown)
present.text.register(Simulation)(simulation_text)
present.markdown.register(Simulation)(simulation_markdown)
present.text.register(RegionResult)(_region_text)
present.markdown.register(RegionResult)(region_markdown)
