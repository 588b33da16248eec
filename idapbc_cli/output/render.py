"""Renderers: pure functions from results to text (rich text, JSON, markdown).

Nothing here computes: every figure comes from a result object of
:mod:`idapbc_cli.analysis.check` or :mod:`idapbc_cli.model.system`.  Text output goes through
rich (colour only on a terminal, honouring ``NO_COLOR``); JSON output is a
plain dict with a ``schema`` key, stable enough to pin in golden files.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

import sympy as sp
from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..analysis.check import SCHEMA, CheckResult, GainBound
from ..analysis.classify import RawClassification
from ..analysis.model_checks import Check, CheckStatus
from ..base import present
from ..base.fmt import exact_and_float, matrix_text, md_inline, num
from .figures_text import performance_lines

VALIDATE_SCHEMA = "idapbc.validate/1"


# ---------------------------------------------------------------------------
# Numbers and matrices
# ---------------------------------------------------------------------------


def matrix_json(Mx: sp.Matrix) -> list[list[Any]]:
    """Floats when numeric, strings (sympy text) when free symbols remain."""
    out: list[list[Any]] = []
    for i in range(Mx.shape[0]):
        row: list[Any] = []
        for e in Mx.row(i):
            row.append(sp.sstr(e) if e.free_symbols else float(sp.N(e, 30)))
        out.append(row)
    return out


def _exact_json(Mx: sp.Matrix) -> list[list[str]] | None:
    if all(e.is_Rational for e in Mx):
        return [[str(e) for e in Mx.row(i)] for i in range(Mx.shape[0])]
    return None


# ---------------------------------------------------------------------------
# JSON
# ---------------------------------------------------------------------------


def check_dict(r: CheckResult, *, exit_code: int) -> dict[str, Any]:
    """The ``idapbc.check/1`` JSON object of one result; ``exit_code`` is the command's (:func:`idapbc_cli.cli.exit_code`)."""
    cm = r.matrices
    tbt = r.two_by_two
    out: dict[str, Any] = {
        "schema": SCHEMA,
        "system": r.system,
        "file": r.path,
        "n": r.n,
        "m": r.m,
        "checks": [c.as_dict() for c in r.checks],
        "gains": list(r.gains),
        "alpha": {g: matrix_json(cm.alpha[g]) for g in cm.gains} if cm else None,
        "beta": matrix_json(cm.beta) if cm else None,
        "exact": (
            {
                "alpha": {g: _exact_json(cm.alpha[g]) for g in cm.gains},
                "beta": _exact_json(cm.beta),
                "rho": str(tbt.rho) if tbt is not None else None,
                "bounds": {g: b.exact for g, b in r.bounds.items()},
            }
            if cm is not None and cm.exact
            else None
        ),
        "eta_skew_norm": r.eta_skew_norm,
        "case": r.case,
        "cases": r.cases,
        "rho": r.rho if tbt is None or not tbt.rho.free_symbols else sp.sstr(tbt.rho),
        "feasible": r.feasible,
        "finsler": (
            {
                "feasible": r.finsler.feasible,
                "null_dim": r.finsler.null_dim,
                "restricted_eigenvalues": list(r.finsler.restricted_eigenvalues),
            }
            if r.finsler
            else None
        ),
        "bounds": {g: b.as_dict() for g, b in r.bounds.items()},
        "method": r.method.value,
        "given_gains": r.given_gains,
        "given_min_eig": r.given_min_eig,
        "given_ok": r.given_ok,
        "lmi": _lmi_dict(r),
        "linearization": r.linearization.as_dict() if r.linearization else None,
        "scan": r.scan.as_dict() if r.scan else None,
        "classical": r.classical.as_dict() if r.classical else None,
        "warnings": [w.as_dict() for w in r.warnings],
        "verdict": r.verdict.value,
        "reason": r.reason,
        "exit_code": exit_code,
    }
    if r.correction is not None:
        out["correction"] = r.correction.as_dict()
    out["robustness"] = r.robustness.as_dict() if r.robustness is not None else None
    out["domain"] = r.domain.as_dict() if r.domain is not None else None
    return out


def _lmi_dict(r: CheckResult) -> dict[str, Any] | None:
    """The LMI outcome; per-gain infima are the exact restricted bounds (no eps shift)."""
    if r.lmi is None:
        return None
    d = r.lmi.as_dict()
    if d.get("per_gain_infimum") is None and r.bounds and len(r.gains) > 1:
        d["per_gain_infimum"] = [r.bounds[g].lower if g in r.bounds else None for g in r.gains]
        d["per_gain_infimum_method"] = "exact: one-gain bound on the null space of the other alphas"
    return d


def to_json(obj: Any) -> str:
    """Stable JSON text (sorted keys off: the schema order is the reading order)."""
    return json.dumps(obj, indent=2, allow_nan=False, default=_default)


def _default(o: Any) -> Any:
    if isinstance(o, sp.Basic):
        return float(o) if o.is_number else sp.sstr(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def validate_dict(system: str, path: str, checks: Sequence[Check]) -> dict[str, Any]:
    """The ``idapbc.validate/1`` JSON object."""
    return {
        "schema": VALIDATE_SCHEMA,
        "system": system,
        "file": path,
        "checks": [c.as_dict() for c in checks],
        "ok": all(c.status is not CheckStatus.FAIL for c in checks),
    }


# ---------------------------------------------------------------------------
# Rich text
# ---------------------------------------------------------------------------

_MARK = {
    CheckStatus.PASS: ("✓", "green"),
    CheckStatus.FAIL: ("✗", "bold red"),
    CheckStatus.SKIP: ("-", "dim"),
    CheckStatus.UNDECIDED: ("?", "yellow"),
    CheckStatus.WARN: ("!", "yellow"),
}
_VERDICT_STYLE = {"pass": "bold green", "fail": "bold red", "inconclusive": "bold yellow"}


def _console(color: bool, width: int) -> Console:
    return Console(
        file=io.StringIO(),
        force_terminal=color,
        no_color=not color,
        color_system="standard" if color else None,
        width=width,
        highlight=False,
        markup=False,  # details carry user text such as [[0, -b*z, b*y]]: never markup
        emoji=False,
        legacy_windows=False,
    )


def _labelled(label: Text | str, body: str, indent: int = 0) -> Table:
    """``label body`` with the body wrapped under itself (a hanging indent)."""
    t = Table.grid(padding=(0, 1), pad_edge=False)
    if indent:
        t.add_column(width=indent - 1, no_wrap=True)
    t.add_column(no_wrap=True)
    t.add_column(overflow="fold")
    row = [""] if indent else []
    t.add_row(*row, label, body)
    return t


def _checks_table(checks: Sequence[Check]) -> Table:
    t = Table(show_header=False, box=None, padding=(0, 1), pad_edge=False)
    t.add_column(no_wrap=True)
    t.add_column(no_wrap=True)
    t.add_column(overflow="fold")
    for c in checks:
        mark, style = _MARK[c.status]
        t.add_row(Text(mark, style=style), Text(c.id, style="bold"), c.detail)
    return t


def validate_text(system: str, path: str, checks: Sequence[Check], *, color: bool = False, width: int = 100) -> str:
    """Human text for ``idapbc validate``."""
    con = _console(color, width)
    nfail = sum(c.status is CheckStatus.FAIL for c in checks)
    con.print(Text.assemble((system, "bold"), f"  ({path})"))
    con.print(_checks_table(checks))
    others = {
        "undecided": sum(c.status is CheckStatus.UNDECIDED for c in checks),
        "skipped": sum(c.status is CheckStatus.SKIP for c in checks),
        "with a warning": sum(c.status is CheckStatus.WARN for c in checks),
    }
    rest = ", ".join(f"{v} {k}" for k, v in others.items() if v)
    if nfail:
        con.print(Text(f"{nfail} check(s) failed" + (f"; {rest}" if rest else ""), style="bold red"))
    elif rest:
        con.print(Text(f"no model check failed; {rest}", style="yellow"))
    else:
        con.print(Text("all model checks pass", style="green"))
    return _finish(con)


def check_text(
    r: CheckResult, *, color: bool = False, width: int = 100, hint_suffix: str = " (check with correct=True)"
) -> str:
    """Human text for ``idapbc check`` (one file)."""
    con = _console(color, width)
    con.print(Text.assemble((r.system, "bold"), f"  ({r.path})  n = {r.n}, m = {r.m}"))
    con.print(Text("Model checks", style="bold underline"))
    con.print(_checks_table(r.checks))
    cm = r.matrices
    if cm is not None:
        con.print(Text("Condition (8): sum_i k_i alpha_i + beta > 0 at q_d", style="bold underline"))
        for g in cm.gains:
            _print_matrix(con, f"alpha[{g}]", cm.alpha[g])
        _print_matrix(con, "beta", cm.beta)
        if r.eta_skew_norm is not None:
            con.print(f"  |S| = |(J - J^T)/2| = {num(r.eta_skew_norm, 4)}")
        if r.finsler is not None:
            con.print(_labelled("Finsler:", r.finsler.detail, indent=2))
        tbt = r.two_by_two
        if tbt is not None:
            cases = ", ".join(r.cases) if r.cases else "undecided"
            con.print(Text.assemble("  case ", (cases, "bold"), f"   rho = {exact_and_float(tbt.rho, 5)}"))
            for label, term in tbt.terms:
                con.print(f"    (15) term {label} = {exact_and_float(term)}")
        if r.bounds:
            method = {"formula-15": "formula (15), cross-checked by the exact bound", "exact": "exact one-gain bound", "lmi": "LMI (cvxpy + Clarabel), verified"}.get(r.method.value, r.method.value)
            parts = []
            for g, b in r.bounds.items():
                text = b.describe(g)
                if b.exact and b.exact not in (text.split()[-1], "0"):
                    text += f"  (= {b.exact})"
                parts.append(text)
            con.print(Text.assemble("  admissible: ", ("; ".join(parts), "bold"), f"   [{method}]"))
        if r.lmi is not None:
            lm = r.lmi
            gains = ", ".join(f"{g} = {num(k)}" for g, k in zip(cm.gains, lm.gains or (), strict=False))
            con.print(
                _labelled(
                    f"LMI {lm.objective.value}:",
                    f"{lm.outcome.value} ({lm.solver}, status {lm.status});"
                    f" gains {gains or '-'}; verified min eig {num(lm.min_eig_verified) if lm.min_eig_verified is not None else '-'};"
                    f" margin eps = {num(lm.margin, 3)}",
                    indent=2,
                )
            )
        if r.given_gains is not None:
            ok = {True: "satisfy", False: "violate", None: "undecided for"}[r.given_ok]
            con.print(
                f"  given gains {', '.join(f'{k} = {num(v)}' for k, v in r.given_gains.items())}"
                f" {ok} (8): min eig = {num(r.given_min_eig or 0.0, 5)}"
            )
    if r.classical is not None:
        con.print(Text("Classical route: V_d = Vdn + V_dh (Vdn solves (5))", style="bold underline"))
        _print_matrix(con, "Hess(Vdn)", r.classical.hessian)
        con.print(f"  {r.classical.detail}")
    lin = r.linearization
    if lin is not None:
        con.print(Text("Linearized closed loop at (q_d, 0)", style="bold underline"))
        gains = ", ".join(f"{k} = {num(v)}" for k, v in lin.gains.items())
        con.print(Text.assemble(f"  at {gains}, Kv = {lin.Kv}: ", (lin.verdict.value, "bold"), f"  (max Re = {num(lin.shown(lin.max_real_part), 4)}{lin.zero_note(lambda t: num(t, 2))})"))
        ev = ", ".join(_eig(complex(lin.shown(z.real), z.imag)) for z in lin.eigenvalues)
        con.print(_labelled("eigenvalues:", ev, indent=2))
        if lin.performance is not None:
            for line in performance_lines(lin.performance, ""):
                label, body = line.split(": ", 1)
                con.print(_labelled(label + ":", body, indent=2))
        from .modes_text import modes_lines

        for line in modes_lines(lin.modes, ""):
            label, body = line.split(": ", 1)
            con.print(_labelled(label + ":", body, indent=2))
    if r.scan is not None:
        con.print(f"  scan: {r.scan.describe()}")
    for w in r.warnings:
        con.print(_labelled(Text.assemble(("warning ", "yellow"), (w.code + ":", "bold yellow")), w.message))
    if r.correction is not None:
        from .render_correction import correction_text_lines

        title, *lines = correction_text_lines(r.correction)
        con.print(Text(title, style="bold underline"))
        for line in lines:
            if r.paper is not None and line.startswith("  verdict (corrected)"):
                continue  # the verdict line below is the corrected design's
            con.print(line, markup=False, highlight=False, soft_wrap=True)
    if r.correction_hint is not None:
        con.print(_labelled(Text("correction:", style="bold"), r.correction_hint + hint_suffix))
    from .render_robust import shown

    if r.robustness is not None and shown(r.robustness):
        from .render_robust import robustness_lines

        title, *lines = robustness_lines(r.robustness)
        con.print(Text(title, style="bold underline"))
        for line in lines:
            con.print(line, markup=False, highlight=False, soft_wrap=True)
    if r.domain is not None:
        from .render_domain import domain_lines

        title, *lines = domain_lines(r.domain)
        con.print(Text(title, style="bold underline"))
        for line in lines:
            con.print(line, markup=False, highlight=False, soft_wrap=True)
    verdict = Text.assemble(("verdict: ", "bold"), (r.verdict.value.upper(), _VERDICT_STYLE[r.verdict.value]))
    con.print(_labelled(verdict, r.reason))
    if r.robustness is not None:
        from .render_robust import robust_verdict_line

        rline = robust_verdict_line(r.robustness)
        if rline is not None:
            con.print(rline, markup=False, highlight=False, soft_wrap=True)
    return _finish(con)


def _finish(con: Console) -> str:
    """The recorded text, without the trailing blanks rich pads table cells with."""
    text: str = con.file.getvalue()  # type: ignore[attr-defined]
    return "\n".join(line.rstrip() for line in text.splitlines()) + "\n"


def _eig(z: complex) -> str:
    if z.imag == 0:
        return num(z.real, 4)
    sign = "+" if z.imag > 0 else "-"
    return f"{num(z.real, 4)} {sign} {num(abs(z.imag), 4)}i"


def _print_matrix(con: Console, label: str, Mx: sp.Matrix) -> None:
    rows = matrix_text(Mx)
    pad = " " * (len(label) + 5)
    for i, row in enumerate(rows):
        con.print(("  " + label + " = " if i == 0 else pad) + row, markup=False)


def _lin_cell(lin: Any, note: str = "") -> str:
    """``hurwitz``, or ``hurwitz (corrected), but time constant 8.2 h`` when a usability warning holds."""
    if lin is None:
        return "-"
    return lin.verdict.value + note + ("" if lin.performance is None else lin.performance.caveat())


def summary_table(
    results: Sequence[CheckResult | tuple[str, int, str]], *, codes: Sequence[int], color: bool = False, width: int = 120
) -> str:
    """One row per file for ``check a.yaml b.yaml``; invalid files as (path, 2, message).

    ``codes`` are the files' exit codes, in order (the CLI's, :func:`idapbc_cli.cli.exit_code`).
    """
    con = _console(color, width)
    t = Table(title="summary", show_lines=False)
    for col in ("file", "system", "case", "rho", "bounds", "linearization", "verdict", "exit"):
        t.add_column(col, overflow="fold")
    for r, code in zip(results, codes, strict=True):
        if isinstance(r, tuple):
            path, _, msg = r
            t.add_row(path, "-", "-", "-", "-", "-", Text("invalid", style="bold red"), str(code))
            continue
        bounds = "; ".join(b.describe(g) for g, b in r.bounds.items()) or "-"
        lin = _lin_cell(r.linearization)
        a = r.correction
        if r.paper is not None and a is not None:  # the corrected law decided: show its figures
            bounds = f"{a.bounds_text()} (corrected)"
            lin = _lin_cell(a.linearization, " (corrected)")
        t.add_row(
            r.path, r.system, ", ".join(r.cases) or "-", num(r.rho, 5) if r.rho is not None else "-",
            bounds, lin, Text(r.verdict.value, style=_VERDICT_STYLE[r.verdict.value]), str(code),
        )
    con.print(t)
    return _finish(con)


def latex_text(r: CheckResult) -> str:
    """``check --latex``: alpha_i of each gain and beta as LaTeX lines (empty without matrices)."""
    cm = r.matrices
    if cm is None:
        return ""
    lines = [f"\\alpha_{{{g}}} = {sp.latex(cm.alpha[g])}" for g in cm.gains]
    lines.append(f"\\beta = {sp.latex(cm.beta)}")
    return "\n".join(lines)


def error_dict(schema: str, file: str, exc: Any) -> dict[str, Any]:
    """The JSON document of a file that could not be read: ``validate`` lists the located
    problems; ``check`` gives the error's message (``exc`` is then that text)."""
    errors = exc if isinstance(exc, str) else [p.as_dict() for p in exc.problems]
    return {"schema": schema, "file": file, "errors": errors}


def classify_dict(r: RawClassification) -> dict[str, Any]:
    """JSON for ``idapbc classify``."""
    tbt = r.two_by_two
    b = r.bound
    return {
        "schema": "idapbc.classify/1",
        "alpha": matrix_json(r.alpha),
        "beta": matrix_json(r.beta),
        "case": tbt.cases[0].value if tbt and tbt.cases else None,
        "cases": [c.value for c in tbt.cases] if tbt else [],
        "rho": float(sp.N(tbt.rho, 30)) if tbt else None,
        "rho_exact": str(tbt.rho) if tbt and tbt.rho.is_Rational else None,
        "terms": {label: float(sp.N(t, 30)) for label, t in tbt.terms} if tbt else {},
        "feasible": r.feasible,
        "bound": {
            "lower": None if b is None else float(sp.N(b, 30)) if isinstance(b, sp.Basic) else b,
            "strict": True,
            "exact": str(b) if isinstance(b, sp.Basic) and b.is_Rational else None,
        },
        "finsler": r.finsler.detail,
    }


def classify_text(r: RawClassification, *, color: bool = False, width: int = 100) -> str:
    """Human text for ``idapbc classify``."""
    con = _console(color, width)
    _print_matrix(con, "alpha", r.alpha)
    _print_matrix(con, "beta", r.beta)
    tbt = r.two_by_two
    if tbt is not None:
        cases = ", ".join(c.value for c in tbt.cases) or "undecided"
        con.print(Text.assemble("case ", (cases, "bold"), f"   rho = {exact_and_float(tbt.rho, 5)}   det beta = {num(tbt.det_beta)}"))
        for label, term in tbt.terms:
            con.print(f"  (15) term {label} = {exact_and_float(term)}")
    b = r.bound
    if b is None:
        con.print(Text(f"no k > 0 satisfies k alpha + beta > 0: {r.finsler.detail}", style="bold red"))
    else:
        exact = f"  (= {b})" if isinstance(b, sp.Basic) and b.is_Rational and not b.is_Integer else ""
        con.print(Text.assemble("admissible: ", (f"k > {num(b)}", "bold"), exact))
    return _finish(con)


def simulate_text(
    system: str, r: Any, names: Sequence[str], csv_path: Any, plot_path: Any, correction: Any = None
) -> str:
    """Human text for ``idapbc simulate`` (with the corrected law's line second when ``correction`` is given)."""
    con = _console(False, 100)
    gains = ", ".join(f"{k} = {num(v)}" for k, v in r.gains.items())
    con.print(f"{system}: simulated {num(r.t_end, 6)} s of {num(r.t_requested, 6)} s at {gains}"
              f" ({r.method}, rtol {r.rtol:g}, atol {r.atol:g}, {r.samples} samples)")
    con.print(f"  q0 = ({', '.join(num(v, 4) for v in r.q0)}), p0 = ({', '.join(num(v, 4) for v in r.p0)})")
    if r.stop_reason == "stalled":
        con.print(f"  the integration stalled at t = {num(r.blew_up_at, 6)} s: the step size collapsed"
                  " (a singularity of M, M_d or an invariant, or finite-time escape)")
    elif r.blew_up_at is not None:
        con.print(f"  the state blew up (non-finite or |x| > 1e6) at t = {num(r.blew_up_at, 6)} s")
    if r.interrupted:
        con.print("  interrupted: the rows written so far are kept")
    con.print(f"  final distance to q_d: {num(r.final_distance, 4)}")
    con.print(f"  max |u|: {num(r.max_abs_u, 4)}")
    trend = "decreased" if r.Hd_decreased else "did not decrease"
    con.print(f"  H_d {trend}: {num(r.Hd_start, 4)} -> {num(r.Hd_end, 4)}")
    if csv_path is not None:
        con.print(f"  wrote {csv_path}")
    if plot_path is not None:
        con.print(f"  wrote {plot_path}")
    text = _finish(con)
    if correction is None:
        return text
    from .render_correction import correction_line

    lines = text.splitlines()
    lines.insert(1, "  " + correction_line(correction))
    return "\n".join(lines) + "\n"


TABLE_BEGIN = "<!-- idapbc table: generated by `idapbc table systems/*.yaml --update systems/README.md` -->"
TABLE_END = "<!-- /idapbc table -->"


def splice_table(doc: str, table: str, where: object) -> str:
    """``doc`` with the text between its table markers replaced by ``table`` (``table --update``).

    The lines keep ``doc``'s line ending.

    Raises
    ------
    UsageError
        When ``doc`` (the file ``where``) lacks a marker, or its end marker comes first
        (located at that marker).
    """
    from ..base.errors import UsageError
    from ..sweeps.writers import line_ending

    if TABLE_BEGIN not in doc or TABLE_END not in doc:
        raise UsageError(f"{where}: no table markers; add the lines {TABLE_BEGIN} and {TABLE_END}")
    head, rest = doc.split(TABLE_BEGIN, 1)
    if TABLE_END not in rest:
        before = doc[: doc.index(TABLE_END)].replace("\r\n", "\n").replace("\r", "\n")
        line, col = before.count("\n") + 1, len(before) - before.rfind("\n")
        raise UsageError(f"{where}:{line}:{col}: the end marker comes before the begin marker {TABLE_BEGIN}")
    _, tail = rest.split(TABLE_END, 1)
    eol = line_ending(doc)
    return head + TABLE_BEGIN + eol + table.replace("\n", eol) + TABLE_END + tail


def _bounds_cell(bounds: Mapping[str, GainBound]) -> str:
    return "; ".join(
        b.describe(g) + (f" (= {b.exact})" if b.exact and "/" in b.exact else "") for g, b in bounds.items()
    ) or "-"


def systems_table(results: Sequence[CheckResult]) -> str:
    """The markdown table of systems/README.md: one row per design, with the source's claim.

    ``results`` come from ``check`` with the correction (``correct=True``): the
    paper's columns show :attr:`CheckResult.paper` (the design as the file gives
    it), then the corrected law's bound and verdict, and its robustness margins (the
    actuator-gain interval, the parameter of M, V, G with the smallest margin).
    """
    head = [
        "system", "n", "m", "gains", "case", "rho", "bound", "LMI", "linearization at the probe", "verdict",
        "corrected bound", "corrected verdict", "actuator gain (corrected)", "smallest parameter margin (corrected)",
        "source's claim",
    ]
    from .render_robust import gain_cell, param_cell

    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for res in results:
        r = res.paper if res.paper is not None else res
        bounds = _bounds_cell(r.bounds)
        lmi = "-"
        if r.lmi is not None:
            lmi = f"{r.lmi.outcome.value} ({r.lmi.solver})"
        lin = "-"
        if r.linearization is not None:
            gains = ", ".join(f"{k} = {num(v)}" for k, v in r.linearization.gains.items())
            lin = f"{r.linearization.verdict.value} at {gains} (max Re {num(r.linearization.shown(r.linearization.max_real_part), 3)})"
        claim = r.claim
        if claim is None:
            said = "not in the paper"
        else:
            agree = claim.verdict == r.verdict.value and (not claim.case or claim.case in r.cases)
            said = md_inline(claim.text) + ("" if agree else f". **Differs**: the tool says {r.verdict.value}")
            if claim.case and claim.case not in r.cases:
                said += f" (cases {', '.join(r.cases) or '-'})"
        a = res.correction
        if a is not None and a.exists and a.result is not None:
            c_bound = "; ".join(
                f"{g} > {num(d['lower'])}" + (f" (= {d['exact']})" if d.get("exact") and "/" in d["exact"] else "")
                if d.get("lower") is not None
                else f"{g}: none"
                for g, d in a.bounds_as_dict().items()
            ) or "-"
            c_verdict = f"**{res.verdict.value}**" + (
                f" (max Re {num(a.linearization.max_real_part, 3)})" if a.linearization is not None else ""
            )
        else:
            c_bound, c_verdict = "-", "no C exists" if a is not None else "-"
        row = [
            f"[{md_inline(r.system)}]({quote(Path(r.path).name)})", str(r.n), str(r.m), ", ".join(r.gains),
            ", ".join(r.cases) or "-", exact_and_float(r.two_by_two.rho, 5) if r.two_by_two else "-",
            bounds, lmi, lin, f"**{r.verdict.value}**", c_bound, c_verdict,
            gain_cell(res.robustness), param_cell(res.robustness), said,
        ]
        lines.append("| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |")
    return "\n".join(lines) + "\n"


present.text.register(CheckResult)(check_text)  # str(result) / Jupyter (idapbc_cli.base.present)
