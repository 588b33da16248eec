"""``idapbc controller``: the control law as code a user can run (Python, C99, LaTeX).

This module owns the export of the complete law that :mod:`idapbc_cli.analysis.simulate`
integrates, at fixed gains::

    u(q, p) = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p)
              - Kv G^T M_d^-1 p - C (q - q_d)

with ``H = 1/2 p^T M^-1 p + V``, ``H_d = 1/2 p^T M_d^-1 p + V_dh`` and
``V_dh = sum_i k_i/2 (z_i - z_i*)^2`` (7).  ``C`` is the optional constant
exactness correction (zero when none is given).

How the code is built
    The parameters are substituted exactly; the entries of ``M``, ``dM/dq_j``,
    ``M_d`` (or ``M_d^-1``, whichever the file gives) and its derivatives,
    ``grad V``, ``G``, the invariants, their gradients and ``J2`` (the blocks
    of :func:`idapbc_cli.analysis.law.law_terms`, which ``simulate`` integrates too)
    become one list of sympy expressions, whose common subexpressions are shared
    (``sympy.cse``) and which are printed by sympy's code printers (never by
    formatting file text).  The rest of the law is assembled numerically at run
    time with small linear solves, so no closed-form ``M^-1`` or ``M_d^-1`` is
    ever formed.  The gains, ``Kv``, ``q_d``, ``z_i*`` and ``C`` are constants
    of the generated code.

Names that reach the code pass the name rule of system files
(:func:`idapbc_cli.model.spec.name_problem`); free text (the system name, the path,
the verdict's sentences) is escaped for the comments of each language at one
place (:func:`comment_text`).

Every output opens with a comment naming the system, the sha256 of its file,
the gains, ``Kv``, whether the law is corrected, and the verdict of ``check``
at exactly these gains (:func:`law_verdict`); then what a test bench needs
(:func:`bench_lines`): the file's units, the equivalent linear feedback K at q_d
and the peak input per unit of initial offset.

For encoders, the Python and C exports also carry ``u_qdot(q, qdot)``, which forms
``p = M(q) qdot`` with the nominal M (the parameters folded in, printed from the
same ``Mq`` block the law uses) and returns ``u(q, p)``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import keyword
import math
import os
import re
import stat
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np
import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.numpy import NumPyPrinter

from .. import __version__
from ..analysis.check import CheckOptions, CheckResult, Verdict, check_system
from ..analysis.closed_loop import Stability
from ..analysis.condition import condition_matrices
from ..analysis.correction import (
    Correction,
    CorrectionAnalysis,
    corrected_linearization,
    correction_for,
    validate_correction,
)
from ..analysis.domain import LawDomain, law_domain
from ..analysis.law import Block, law_terms
from ..base.deadline import step
from ..base.errors import Problem, SpecError, UsageError
from ..base.fmt import num
from ..base.naming import API, CLI, Naming
from ..base.reprs import short_repr
from ..model.spec import name_problem
from ..model.system import MAX_GAIN, System

FloatArray = np.ndarray


class Lang(StrEnum):
    """Target language of an export."""

    PYTHON = "python"
    C = "c"
    LATEX = "latex"


@dataclass(frozen=True)
class CorrectedLinearization:
    """The linearized closed loop of the corrected law at the exported gains.

    Attributes
    ----------
    stability : Stability
        hurwitz, marginal or unstable (decided at 50 digits).
    max_real_part : float
        The largest real part of its eigenvalues.
    """

    stability: Stability
    max_real_part: float


@dataclass(frozen=True)
class LawVerdict:
    """What ``check`` says about the exported law at exactly its gains.

    Attributes
    ----------
    verdict : Verdict
        The verdict that decides whether the export needs ``--allow-fail``.
        Without a correction it is ``check``'s; with one it is the corrected
        design's (:func:`idapbc_cli.analysis.check.check_corrected`).
    reason : str
        ``check``'s sentence for the uncorrected law at these gains.
    check_verdict : Verdict
        ``check``'s verdict for the uncorrected law at these gains.
    corrected : CorrectedLinearization or None
        The corrected linearization, when a correction is given.
    corrected_reason : str or None
        The sentence of the corrected verdict (:func:`idapbc_cli.analysis.reasons.corrected_reason`).
    """

    verdict: Verdict
    reason: str
    check_verdict: Verdict
    corrected: CorrectedLinearization | None = None
    corrected_reason: str | None = None

    def __repr__(self) -> str:
        """``LawVerdict(verdict=fail, check_verdict=fail, corrected=..., max_re=...)``, at most 200 characters."""
        c = self.corrected
        return short_repr("LawVerdict", [
            ("verdict", self.verdict), ("check_verdict", self.check_verdict),
            ("corrected", None if c is None else c.stability), ("max_re", None if c is None else c.max_real_part),
            ("summary", self.summary),
        ])

    @property
    def summary(self) -> str:
        """One sentence for a refusal: ``check``'s reason, or the corrected linearization's verdict."""
        if self.corrected is None:
            return self.reason
        return str(self.corrected_reason)

    def lines(self) -> list[str]:
        """The verdict as header lines (unwrapped).

        Returns
        -------
        list of str
            One line without a correction; with one, check's line and the
            corrected linearization's line.
        """
        if self.corrected is None:
            return [f"check at these gains: {self.check_verdict.value}: {self.reason}"]
        return [
            f"check (uncorrected law) at these gains: {self.check_verdict.value}: {self.reason}",
            f"corrected law at these gains: {self.verdict.value}: {self.corrected_reason}",
        ]


@dataclass(frozen=True)
class ControllerCode:
    """One exported law.

    Attributes
    ----------
    lang : Lang
        The language of ``source``.
    name : str
        The identifier prefix (the C function is ``<name>_u``).
    system : str
        The system's name.
    source : str
        The generated text (Python module, C file or LaTeX).
    header : str or None
        The C header (``lang`` C only).
    gains : dict of str to float
        The gains folded into the law.
    Kv : tuple of tuple of float
        The damping gain folded into the law (m x m).
    correction : tuple of tuple of float or None
        The correction C (m x n) folded into the law, or None.
    sha256 : str or None
        The sha256 of the system file, None when it could not be read.
    verdict : LawVerdict
        What ``check`` says at these gains.
    shared_subexpressions : int
        The number of common subexpressions ``sympy.cse`` found.
    """

    lang: Lang
    name: str
    system: str
    source: str
    header: str | None
    gains: dict[str, float]
    Kv: tuple[tuple[float, ...], ...]
    correction: tuple[tuple[float, ...], ...] | None
    sha256: str | None
    verdict: LawVerdict
    shared_subexpressions: int

    #: The box around q_d in which the law is defined; the exported code refuses q outside it.
    domain: LawDomain | None = None

    @property
    def corrected(self) -> bool:
        """Whether the law carries a correction C."""
        return self.correction is not None

    def __repr__(self) -> str:
        """``ControllerCode('pendubot', lang=python, verdict=fail, gains={k: 3000}, ...)``, at most 200 characters."""
        return short_repr("ControllerCode", [
            ("lang", self.lang), ("verdict", self.verdict.verdict), ("gains", self.gains), ("corrected", self.corrected),
            ("source", f"{len(self.source)} characters"),
        ], lead=self.system)

    @property
    def exportable(self) -> bool:
        """False when the verdict is fail (exporting then needs ``--allow-fail``)."""
        return self.verdict.verdict is not Verdict.FAIL


# ---------------------------------------------------------------------------
# Gains, Kv, correction: validated inputs
# ---------------------------------------------------------------------------


def default_gains(
    system: System,
    gain_args: Mapping[str, str],
    *,
    correction: Correction | None = None,
    purpose: str = "export",
    naming: Naming = CLI,
) -> dict[str, float]:
    """The gains of the law: ``--gain`` values, else the file's ``gains:``, else the probe of ``check``.

    The one rule of ``controller``, ``simulate`` and ``ip.controller``.  Given
    gains are taken as they are (:func:`idapbc_cli.model.gains.resolve_gains`), whatever
    ``check`` says about the design: the verdict at these gains is
    :func:`law_verdict`'s.  Without them, the probe of ``check``; with a
    correction, the corrected design's probe from check's one pipeline
    (:func:`idapbc_cli.analysis.check.check_corrected`: twice each corrected lower bound,
    1 where it is 0; several gains: twice the corrected LMI's gains).

    Parameters
    ----------
    system
        A built system.
    gain_args
        ``--gain NAME=VALUE`` pairs (expression text).
    correction
        The correction of the law, or None.
    purpose
        What the gains are for, in messages: ``"export"``, ``"simulate"``.
    naming
        How messages name ``--gain`` and ``--set`` (:mod:`idapbc_cli.base.naming`; the API: ``gains``, ``set``).

    Returns
    -------
    dict of str to float
        One value per gain name.

    Raises
    ------
    UsageError
        Free parameters, a bad ``--gain``, or no gains to be found (e.g. no gain
        satisfies (8)).
    """
    step("default gains")
    from ..model.gains import resolve_gains

    _require_numbers(system, purpose, naming)
    given = resolve_gains(system, gain_args, label=naming("gains"))
    if given is not None:
        return {k: float(sp.N(v, 30)) for k, v in given.items()}
    res = check_system(system, CheckOptions())
    if correction is not None and res.matrices is not None:
        from ..analysis.check import check_corrected

        res_c = check_corrected(system, res.matrices, correction, CheckOptions(), checks=res.checks)
        probe = dict(res_c.linearization.gains) if res_c.linearization is not None else None
        if probe is None:
            raise UsageError(
                f"{system.spec.path}: no gains to {purpose}: condition (8) with beta_C has no verified solution;"
                f" give {_gains_hint(naming)}"
            )
        return probe
    if res.linearization is not None:
        return dict(res.linearization.gains)
    raise UsageError(f"{system.spec.path}: no gains to {purpose} ({res.reason}); give {_gains_hint(naming)}")


def _gains_hint(naming: Naming) -> str:
    return "--gain NAME=VALUE" if naming.cli else "gains={NAME: VALUE}"


def _require_names(system: System) -> None:
    """Every name that reaches the generated code passes the name rule of system files.

    A file's names have passed it already (:func:`idapbc_cli.model.spec.name_problem`);
    this refuses a :class:`~idapbc_cli.model.system.System` built another way.
    """
    named = [("coordinate", str(x)) for x in system.q] + [("parameter", str(x)) for x in system.params]
    named += [("gain", g) for g in system.gain_names]
    for what, value in named:
        problem = name_problem(value)
        if problem is not None:
            raise UsageError(f"{system.spec.path}: {what} {value!r}: {problem}")


def _require_numbers(system: System, purpose: str = "export", naming: Naming = CLI) -> None:
    if system.free:
        free = ", ".join(map(str, system.free))
        how = "--set" if naming.cli else "ip.load(..., set=...)"
        raise UsageError(f"{system.spec.path}: cannot {purpose} with free parameters {free}: give values with {how}")


def _gain_vector(system: System, gains: Mapping[str, float], naming: Naming = CLI) -> dict[str, float]:
    unknown = [g for g in gains if g not in system.gain_names]
    if unknown:
        raise UsageError(
            f"{naming('gains')} {unknown[0]}: unknown gain '{unknown[0]}' (gains of {system.name}: {', '.join(system.gain_names)})"
        )
    missing = [g for g in system.gain_names if g not in gains]
    if missing:
        raise UsageError(f"no value for gain(s) {', '.join(missing)}: give {_gains_hint(naming)} or gains: in the file")
    out: dict[str, float] = {}
    for g in system.gain_names:
        v = float(gains[g])
        if not (np.isfinite(v) and v > 0):
            raise UsageError(f"gain {g} = {v!r}: the gains k_i of V_dh (7) must be positive")
        out[g] = v
    return out


def _float_matrix(a: Any, rows: int, cols: int, what: str) -> FloatArray:
    try:
        if isinstance(a, sp.MatrixBase):
            arr = np.array(a.evalf(30).tolist(), dtype=float)
        else:
            arr = np.array(a, dtype=float)
    except (TypeError, ValueError):
        shown = repr(a) if len(repr(a)) <= 60 else repr(a)[:57] + "..."
        raise UsageError(f"{what}: expected a {rows} x {cols} matrix of numbers, got {shown}") from None
    if arr.size != rows * cols:
        raise UsageError(f"{what}: expected a {rows} x {cols} matrix, got shape {arr.shape}")
    arr = arr.reshape(rows, cols)
    if not np.all(np.isfinite(arr)):
        raise UsageError(f"{what}: every entry must be a finite number")
    return arr


def _with_kv(system: System, Kv: FloatArray | None) -> System:
    """``system`` with its ``Kv`` replaced by the exact rationals of ``Kv`` (when given)."""
    if Kv is None:
        return system
    exact = sp.Matrix([[sp.Rational(float(x)) for x in row] for row in Kv.tolist()])
    return dataclasses.replace(system, Kv=exact)


def _kv_values(system: System) -> FloatArray:
    return np.asarray(system.kv_floats(), dtype=float)  # the one conversion (model.System)


def _gain_text(v: float) -> str:
    """A float as positional decimal text that parses back to the same float."""
    return str(np.format_float_positional(v, unique=True, trim="-"))


# ---------------------------------------------------------------------------
# The verdict at exactly these gains
# ---------------------------------------------------------------------------


def law_verdict(
    system: System, gains: Mapping[str, float], correction: Correction | None = None
) -> tuple[LawVerdict, CheckResult]:
    """``check``'s verdict at exactly ``gains`` (and the system's ``Kv``); with a correction, its own.

    Parameters
    ----------
    system
        A built system (its ``Kv`` is the one exported).
    gains
        The exported gains.
    correction
        The correction applied, or None.  Its verdict comes from
        :func:`idapbc_cli.analysis.check.check_corrected` (docs/method.md, "The
        exactness correction"), the pipeline ``check --correct`` uses.

    Returns
    -------
    (LawVerdict, CheckResult)
        The verdict for the header, and the full check result (uncorrected law).
    """
    verdict, res, _ = _law_check(system, gains, correction)
    return verdict, res


def _law_check(
    system: System, gains: Mapping[str, float], correction: Correction | None
) -> tuple[LawVerdict, CheckResult, CheckResult | None]:
    """:func:`law_verdict`, and ``check_corrected``'s result at these gains (None without a correction)."""
    res = check_system(system, CheckOptions(gains={g: _gain_text(v) for g, v in gains.items()}))
    if correction is None:
        return LawVerdict(res.verdict, res.reason, res.verdict), res, None
    cm = res.matrices
    if cm is None or cm.symbolic:
        return LawVerdict(res.verdict, res.reason, res.verdict, None), res, None
    from ..analysis.check import check_corrected

    res_c = check_corrected(system, cm, correction, CheckOptions(gains={g: _gain_text(v) for g, v in gains.items()}), checks=res.checks)
    # The corrected loop at these gains is shown also where (8) with beta_C already decides.
    lc = res_c.linearization or corrected_linearization(cm, correction, gains, _kv_values(system))
    lin = CorrectedLinearization(lc.verdict, lc.max_real_part)
    reason = CorrectionAnalysis(correction, res_c, None).reason
    return LawVerdict(res_c.verdict, res.reason, res.verdict, lin, reason), res, res_c


# ---------------------------------------------------------------------------
# The symbolic pieces of the law
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Law:
    n: int
    m: int
    nz: int
    md_inverse: bool
    has_j2: bool
    blocks: tuple[Block, ...]  # as law_terms gives them, in fresh symbols, printable
    q: tuple[sp.Symbol, ...]
    p: tuple[sp.Symbol, ...]
    names: tuple[str, ...]
    K: tuple[float, ...]
    z_star: tuple[float, ...]
    qd: tuple[float, ...]
    Kv: FloatArray
    C: FloatArray
    exact_params: dict[str, sp.Expr]
    # the grounded sympy objects, for LaTeX
    M: sp.Matrix
    V: sp.Expr
    G: sp.Matrix
    Md_x: sp.Matrix
    J2: sp.Matrix | None
    zs: tuple[sp.Expr, ...]
    z_star_exact: tuple[sp.Expr, ...]


def _rewrite(e: sp.Expr) -> sp.Expr:
    """sec, csc and cot as 1/cos, 1/sin and cos/sin: every printer knows those."""
    return e.replace(sp.sec, lambda a: 1 / sp.cos(a)).replace(sp.csc, lambda a: 1 / sp.sin(a)).replace(
        sp.cot, lambda a: sp.cos(a) / sp.sin(a)
    )


def _build_law(system: System, gains: Mapping[str, float], Kv: FloatArray, C: FloatArray) -> _Law:
    s = system
    _require_numbers(s)
    pv = s.param_values
    n = s.n
    terms = law_terms(s)  # the blocks simulate integrates (one definition)
    # Fresh symbols: the generated code never uses a name from the file.
    qs = tuple(sp.Symbol(f"q_{i + 1}", real=True) for i in range(n))
    ps = tuple(sp.Symbol(f"p_{i + 1}", real=True) for i in range(n))
    ren = dict(zip(s.q, qs, strict=True)) | dict(zip(s.p, ps, strict=True))

    def g(e: Any) -> Any:
        return e.xreplace(ren)

    blocks = tuple(dataclasses.replace(b, entries=tuple(_rewrite(g(e)) for e in b.entries)) for b in terms.blocks)
    Mq, V, G, Md_x, zs = g(terms.M), g(terms.V), g(terms.G), g(terms.Md_x), tuple(g(z) for z in terms.zs)
    J2 = g(terms.J2) if terms.J2 is not None else None
    md_inverse = terms.md_inverse
    z_star_exact = terms.z_star
    z_star = terms.z_star_floats
    qd = s.qd_floats()
    K = tuple(float(gains[inv.gain]) for inv in s.invariants)
    exact_params = {str(k): v for k, v in pv.items()}
    return _Law(
        n, s.m, len(zs), md_inverse, J2 is not None, blocks, qs, ps, tuple(str(x) for x in s.q),
        K, z_star, qd, Kv, C, exact_params, Mq, V, G, Md_x, J2, zs, z_star_exact,
    )


def _cse(law: _Law) -> tuple[list[tuple[sp.Symbol, sp.Expr]], list[sp.Expr]]:
    entries = [e for b in law.blocks for e in b.entries]
    reps, reduced = sp.cse(entries, symbols=sp.numbered_symbols("w_"), order="none")
    return list(reps), list(reduced)


def _used_symbols(law: _Law, reps: Sequence[tuple[sp.Symbol, sp.Expr]], reduced: Sequence[sp.Expr]) -> set[sp.Symbol]:
    used: set[sp.Symbol] = set()
    for _, e in reps:
        used |= e.free_symbols  # type: ignore[arg-type]
    for e in reduced:
        used |= e.free_symbols  # type: ignore[arg-type]
    return used


# ---------------------------------------------------------------------------
# Header comment
# ---------------------------------------------------------------------------


def _escape_char(ch: str) -> str:
    return ch.encode("unicode_escape", "backslashreplace").decode("ascii")


def comment_text(text: str, lang: Lang) -> str:
    """Untrusted text (a name, a path, a sentence) made inert inside a comment of ``lang``.

    This is the one escape of the comments of generated code.  Every character
    that is not printable (controls, line and paragraph separators, bidi
    controls, lone surrogates) becomes its ``\\x``/``\\u`` escape, so the text
    stays on its line: nothing can end a ``#`` or ``%`` comment.  In C, a ``*``
    and a ``/`` never touch (``/*`` in a comment is a -Wcomment error, ``*/``
    would close it) and neither do two ``?`` (trigraphs such as ``??/``).  The
    Python export opens with a coding line, so no comment can declare another
    source encoding.

    Parameters
    ----------
    text
        Any text.
    lang
        The target language.

    Returns
    -------
    str
        One line, safe inside a comment of ``lang``.
    """
    out = "".join(ch if ch.isprintable() else _escape_char(ch) for ch in text)
    if lang is Lang.C:
        out = re.sub(r"(?<=\*)(?=/)|(?<=/)(?=\*)", " ", out)
        out = re.sub(r"\?(?=\?)", "? ", out)
    return out


def _fmt(v: float) -> str:
    return repr(float(v))


def _matrix_text(a: FloatArray) -> str:
    return "[" + ", ".join("[" + ", ".join(_fmt(x) for x in row) + "]" for row in a.tolist()) + "]"


def _sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def header_lines(
    system: System,
    sha: str | None,
    gains: Mapping[str, float],
    Kv: FloatArray,
    C: FloatArray | None,
    verdict: LawVerdict,
    lang: Lang,
    more: Sequence[str] = (),
) -> list[str]:
    """The comment every export opens with, as lines without comment markers.

    Parameters
    ----------
    system
        The exported system.
    sha
        The sha256 of its file (None: not readable).
    gains, Kv, C
        The exported gains, damping and correction (None: not corrected).
    verdict
        :func:`law_verdict` at these gains.
    lang
        The target language (named in the last line).
    more
        Further lines before the last one (:func:`bench_lines`).

    Returns
    -------
    list of str
        Lines wrapped at 96 characters, continuations indented by four spaces.
    """
    lines = [
        "idapbc controller: the IDA-PBC control law u(q, p), (3) with V_d = V_dh",
        f"system: {system.name}",
        f"file: {system.spec.path}",
        f"sha256: {sha if sha is not None else 'unavailable (file not readable)'}",
        "gains: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in gains.items()),
        f"Kv: {_matrix_text(Kv)}",
        (f"corrected: yes, u_C = u - C (q - q_d) with C = {_matrix_text(C)}" if C is not None else "corrected: no"),
    ]
    lines += verdict.lines()
    lines += list(more)
    lines.append(f"generated by idapbc {__version__} (idapbc controller --lang {lang.value}); do not edit")
    out: list[str] = []
    for line in lines:
        out += textwrap.wrap(comment_text(line, lang), 96, subsequent_indent="    ", break_long_words=False, break_on_hyphens=False) or [""]
    return out


def _unit_or(unit: str | None) -> str:
    return unit if unit is not None else "not stated"


def units_lines(system: System) -> list[str]:
    """The header's units: the file's ``units:`` (docs/system-file.md, "Units"), or that it states none.

    Parameters
    ----------
    system
        The exported system.

    Returns
    -------
    list of str
        One line of units (and one of the file's note, when it has one).
    """
    u = system.spec.units
    if u is None:
        return ["units: the file states no units (no units: key); q, time and u are in the file's own units"]
    coords = ", ".join(f"{x} [{_unit_or(u.coordinate(str(x)))}]" for x in system.q)
    inputs = ", ".join(f"u{j + 1} [{v}]" for j, v in enumerate(u.inputs)) if u.inputs is not None else "not stated"
    out = [f"units (from the file): {coords}; time [{_unit_or(u.time)}]; inputs: {inputs}"]
    if u.note is not None:
        out.append(f"units note: {u.note}")
    return out


def _row(values: Sequence[float]) -> str:
    return "[" + ", ".join(num(x, 4) for x in values) + "]"


def bench_lines(
    system: System,
    gains: Mapping[str, float],
    Kv: FloatArray,
    correction: Correction | None,
    result: CheckResult,
    corrected_result: CheckResult | None = None,
) -> list[str]:
    """The header's lines for a test bench: units, the linear feedback K at q_d and the effort.

    K and the effort are the figures ``check`` prints for the exported law
    (docs/method.md, "Closed-loop figures" and "Effort"): read from the check
    result's linearization (``corrected_result``'s when ``correction`` is given);
    where check formed none (it decided before linearizing, e.g. the gains violate
    (8)), assembled by :func:`idapbc_cli.analysis.performance.linear_law`.

    Parameters
    ----------
    system
        The exported system (its ``Kv`` folded in).
    gains, Kv
        The exported gains and damping.
    correction
        The exported correction, or None.
    result
        ``check`` at these gains (:func:`law_verdict`): K needs its condition
        matrices and a model that passes its checks, as check's figures do.
    corrected_result
        ``check_corrected`` at these gains (with ``correction``), or None.

    Returns
    -------
    list of str
        Unwrapped lines.
    """
    from ..analysis.condition import corrected
    from ..analysis.model_checks import CheckStatus
    from ..analysis.performance import linear_law

    lines = units_lines(system)
    cm = result.matrices
    failed = next((c.id for c in result.checks if c.status is CheckStatus.FAIL), None)
    if cm is None or cm.symbolic or failed is not None:
        why = f"model check '{failed}' failed" if failed is not None else "no condition matrices at q_d"
        return [*lines, f"linear feedback at q_d: not available ({why})"]
    judged = result if correction is None else corrected_result
    lin = judged.linearization if judged is not None else None
    perf = lin.performance if lin is not None else None
    if perf is not None:
        fb, eff = perf.feedback, perf.effort
    else:
        if correction is not None:
            cm = corrected(cm, correction)
        try:
            fb, eff = linear_law(system, cm, gains, Kv)
        except np.linalg.LinAlgError:
            return [*lines, "linear feedback at q_d: not available (G^T G, M or M_d is singular at q_d)"]
    K = np.array(fb.K_qqdot)
    rows = "; ".join(_row(r) for r in K)
    lines.append(
        f"linear feedback at q_d: u ~ u* - K (x - x_d), x = (q, qdot): K = {rows} (|K| = {num(fb.norm, 4)}),"
        f" u* = {_row(fb.u_star)}; K is in input units per coordinate unit (q columns) and per"
        " coordinate unit per time unit (qdot columns)"
    )
    if eff is None:
        lines.append(
            "peak |u - u*| per initial offset: none (the linearized loop does not decay, sigma <= 0,"
            " or its response leaves float64's range)"
        )
    else:
        units = system.spec.units
        t_unit = units.time if units is not None and units.time is not None else "time units"
        lines.append(
            "peak |u - u*| per initial offset (linearized loop from rest, over "
            f"{num(eff.horizon, 3)} {t_unit}): " + ", ".join(eff.phrases())
        )
    return lines


# ---------------------------------------------------------------------------
# Python
# ---------------------------------------------------------------------------


#: Integers up to this size are exact doubles and print as integers; larger ones as floating literals.
_EXACT_INT = 2**53


def _big(p: int) -> bool:
    return abs(p) > _EXACT_INT


class _PyPrinter(NumPyPrinter):
    """numpy printer; floats keep every digit, integers beyond 2^53 print as floats.

    A Python integer too large for a double raises OverflowError when numpy
    meets it; :func:`idapbc_cli.analysis.law.law_terms` refuses such numbers, and those
    that remain print as the double they stand for, as in the C export.
    """

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": True, "inline": True})

    def _print_Integer(self, expr: sp.Integer) -> str:
        return repr(float(expr)) if _big(int(expr)) else super()._print_Integer(expr)

    def _print_Rational(self, expr: sp.Rational) -> str:
        if _big(int(expr.p)) or _big(int(expr.q)):
            return repr(float(expr))
        return str(super()._print_Rational(expr))


def _py_array(a: FloatArray) -> str:
    return "numpy.array(" + repr(np.asarray(a, dtype=float).tolist()) + ", dtype=float)"


def _python(
    law: _Law, head: list[str], system: System, sha: str | None, gains: Mapping[str, float], corrected: bool,
    verdict: LawVerdict, domain: LawDomain,
) -> tuple[str, int]:
    reps, reduced = _cse(law)
    pr = _PyPrinter()
    n, m = law.n, law.m
    # The coding line comes first: a later comment can then declare no other encoding (PEP 263).
    out = ["# -*- coding: utf-8 -*-"] + [f"# {h}" if h else "#" for h in head]
    out += [
        '"""The IDA-PBC control law u(q, p) exported by idapbc (see the comment above).',
        "",
        "    u = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p)",
        "        - Kv G^T M_d^-1 p - C (q - q_d)",
        "",
        "with H = 1/2 p^T M^-1 p + V and H_d = 1/2 p^T M_d^-1 p + V_dh,",
        "V_dh = sum_i K[i]/2 (z_i - Z_STAR[i])^2.  Only numpy is needed.  The law reads",
        "K, Z_STAR, KV, C and Q_D at every call; the model terms have the parameters",
        "folded in.  u_qdot(q, qdot) takes encoder readings: it forms p = M(q) qdot",
        "with the nominal M of mass(q) and returns u(q, p).",
        '"""',
        "",
        "import numpy",
        "",
        f"SYSTEM = {system.name!r}",
        f"SHA256 = {sha!r}",
        f"COORDINATES = {law.names!r}",
        "#: Number of coordinates n and of inputs m.",
        f"N = {n}",
        f"M = {m}",
        f"GAINS = {dict((k, float(v)) for k, v in gains.items())!r}",
        "#: The gain of each invariant z_i (invariants sharing a gain name share its value).",
        f"K = {_py_array(np.array(law.K))}",
        f"Q_D = {_py_array(np.array(law.qd))}",
        "#: z_i(q_d).",
        f"Z_STAR = {_py_array(np.array(law.z_star))}",
        f"KV = {_py_array(law.Kv)}",
        "#: The exactness correction (zero when the law is not corrected).",
        f"C = {_py_array(law.C)}",
        f"CORRECTED = {corrected!r}",
        f"VERDICT = {verdict.verdict.value!r}",
        "#: The parameter values folded into the model terms.",
        "PARAMETERS = {" + ", ".join(f"{k!r}: {float(sp.N(v, 30))!r}" for k, v in law.exact_params.items()) + "}",
        "",
        "",
        "def _model(q, p):",
        '    """M, dM/dq_j, M_d (or M_d^-1), its derivatives, grad V, G, z, grad z and J2 at (q, p)."""',
    ]
    used = _used_symbols(law, reps, reduced)
    for i, (qs, nm) in enumerate(zip(law.q, law.names, strict=True)):
        if qs in used:
            out.append(f"    {qs} = q[{i}]  # {comment_text(nm, Lang.PYTHON)}")
    for i, ps in enumerate(law.p):
        if ps in used:
            out.append(f"    {ps} = p[{i}]")
    for sym, e in reps:
        out.append(f"    {sym} = {pr.doprint(e)}")
    k = 0
    names = []
    for b in law.blocks:
        vals = [pr.doprint(e) for e in reduced[k : k + len(b.entries)]]
        k += len(b.entries)
        size = int(np.prod(b.shape))
        body = "[" + ", ".join(vals) + "]" if size else "[]"
        out.append(f"    {b.name} = numpy.array({body}, dtype=float).reshape({b.shape!r})")
        names.append(b.name)
    out.append(f"    return {', '.join(names)}")
    j2 = " + J2 @ w" if law.has_j2 else ""
    out += ["", *_py_domain(domain)]
    out += [
        "",
        "",
        "def u(q, p):",
        '    """The control input u(q, p), an array of M entries.',
        "",
        "    Parameters",
        "    ----------",
        "    q, p : array_like, shape (N,)",
        "        Coordinates (in the order of COORDINATES) and momenta p = M(q) q'.",
        "",
        "    Returns",
        "    -------",
        "    numpy.ndarray, shape (M,)",
        '    """',
        "    q = numpy.asarray(q, dtype=float).reshape(N)",
        "    p = numpy.asarray(p, dtype=float).reshape(N)",
        "    _check_domain(q)",
        f"    {', '.join(names)} = _model(q, p)",
        "    a = numpy.linalg.solve(Mq, p)  # M^-1 p",
        "    dH = numpy.array([-0.5 * a @ dM[j] @ a for j in range(N)]) + gradV",
        "    gradVd = (K * (z - Z_STAR)) @ gz",
    ]
    if law.md_inverse:
        out += [
            "    w = Mdx @ p  # M_d^-1 p",
            "    dHd = numpy.array([0.5 * p @ dMdx[j] @ p for j in range(N)]) + gradVd",
            f"    inner = dH - numpy.linalg.solve(Mdx, numpy.linalg.solve(Mq, dHd)){j2}",
        ]
    else:
        out += [
            "    w = numpy.linalg.solve(Mdx, p)  # M_d^-1 p",
            "    dHd = numpy.array([-0.5 * w @ dMdx[j] @ w for j in range(N)]) + gradVd",
            f"    inner = dH - Mdx @ numpy.linalg.solve(Mq, dHd){j2}",
        ]
    out += [
        "    out = numpy.linalg.solve(G.T @ G, G.T @ inner) - KV @ (G.T @ w) - C @ (q - Q_D)",
        "    if not numpy.all(numpy.isfinite(out)):",
        "        raise OutsideDomainError(f'u is not finite at q = {q.tolist()!r} (inside the box: a singularity off the axes)')",
        "    return out",
        "",
    ]
    out += _python_qdot(law, pr)
    return "\n".join(out), len(reps)


def _mass_block(law: _Law) -> Block:
    return next(b for b in law.blocks if b.name == "Mq")


def _mass_cse(law: _Law) -> tuple[list[tuple[sp.Symbol, sp.Expr]], list[sp.Expr], set[sp.Symbol]]:
    """The law's ``Mq`` block after common-subexpression elimination, and the symbols it uses."""
    reps, reduced = sp.cse(list(_mass_block(law).entries), symbols=sp.numbered_symbols("w_"), order="none")
    used: set[sp.Symbol] = set()
    for _, e in reps:
        used |= e.free_symbols  # type: ignore[arg-type]
    for e in reduced:
        used |= e.free_symbols  # type: ignore[arg-type]
    return reps, reduced, used


def _python_qdot(law: _Law, pr: _PyPrinter) -> list[str]:
    """``mass(q)`` (the nominal M, from the law's own ``Mq`` block) and ``u_qdot(q, qdot)``."""
    reps, reduced, used = _mass_cse(law)
    out = [
        "",
        "def mass(q):",
        '    """The nominal inertia matrix M(q) of the law (the parameters folded in), shape (N, N)."""',
        "    q = numpy.asarray(q, dtype=float).reshape(N)",
    ]
    for i, (qs, nm) in enumerate(zip(law.q, law.names, strict=True)):
        if qs in used:
            out.append(f"    {qs} = q[{i}]  # {comment_text(nm, Lang.PYTHON)}")
    for sym, e in reps:
        out.append(f"    {sym} = {pr.doprint(e)}")
    vals = ", ".join(pr.doprint(e) for e in reduced)
    out += [
        f"    return numpy.array([{vals}], dtype=float).reshape(({law.n}, {law.n}))",
        "",
        "",
        "def u_qdot(q, qdot):",
        '    """The control input from encoder readings: u(q, M(q) qdot), with the nominal M of mass().',
        "",
        "    Parameters",
        "    ----------",
        "    q, qdot : array_like, shape (N,)",
        "        Coordinates (in the order of COORDINATES) and their time derivatives.",
        "",
        "    Returns",
        "    -------",
        "    numpy.ndarray, shape (M,)",
        '    """',
        "    q = numpy.asarray(q, dtype=float).reshape(N)",
        "    qdot = numpy.asarray(qdot, dtype=float).reshape(N)",
        "    return u(q, mass(q) @ qdot)",
        "",
    ]
    return out


# ---------------------------------------------------------------------------
# C99
# ---------------------------------------------------------------------------


class _CPrinter(C99CodePrinter):
    """C99 printer using only math.h functions (no M_PI-style macros, which C99 lacks)."""

    def __init__(self) -> None:
        super().__init__({"math_macros": {}})

    def _print_NumberSymbol(self, expr: sp.Expr) -> str:
        return _c_double(float(expr))

    _print_Pi = _print_NumberSymbol
    _print_Exp1 = _print_NumberSymbol
    _print_EulerGamma = _print_NumberSymbol
    _print_GoldenRatio = _print_NumberSymbol
    _print_Catalan = _print_NumberSymbol

    def _print_Float(self, expr: sp.Expr) -> str:
        return _c_double(float(expr))

    def _print_Integer(self, expr: sp.Integer) -> str:
        # beyond 2^63 no C integer type holds it; beyond 2^53 it is no exact double anyway
        return _c_double(float(expr)) if _big(int(expr)) else str(super()._print_Integer(expr))

    def _print_Rational(self, expr: sp.Rational) -> str:
        if _big(int(expr.p)) or _big(int(expr.q)):
            return _c_double(float(expr))  # one correctly rounded literal, not p.0/q.0
        return str(super()._print_Rational(expr))


def _c_double(v: float) -> str:
    text = repr(float(v))
    return text if any(c in text for c in ".en") else text + ".0"


def _c_array(v: Sequence[float]) -> str:
    return "{" + ", ".join(_c_double(x) for x in v) + "}" if len(v) else "{0.0}"


_C_SOLVE = """\
/* Solve a x = b for x in place (a: n x n row-major, destroyed; b: n, becomes x).
   Gaussian elimination with partial pivoting; a singular a gives inf or nan. */
static void {name}_solve(int n, double *a, double *b)
{{
    int i, j, k, piv;
    double t, f;
    for (k = 0; k < n; ++k) {{
        piv = k;
        for (i = k + 1; i < n; ++i)
            if (fabs(a[i * n + k]) > fabs(a[piv * n + k]))
                piv = i;
        if (piv != k) {{
            for (j = 0; j < n; ++j) {{
                t = a[k * n + j]; a[k * n + j] = a[piv * n + j]; a[piv * n + j] = t;
            }}
            t = b[k]; b[k] = b[piv]; b[piv] = t;
        }}
        for (i = k + 1; i < n; ++i) {{
            f = a[i * n + k] / a[k * n + k];
            for (j = k; j < n; ++j)
                a[i * n + j] -= f * a[k * n + j];
            b[i] -= f * b[k];
        }}
    }}
    for (i = n - 1; i >= 0; --i) {{
        t = b[i];
        for (j = i + 1; j < n; ++j)
            t -= a[i * n + j] * b[j];
        b[i] = t / a[i * n + i];
    }}
}}
"""


def c_identifier(name: str) -> str:
    """``name`` as a C identifier: other characters become ``_``; a leading digit gets a ``_``.

    Parameters
    ----------
    name
        Any text (a system name).

    Returns
    -------
    str
        Matches ``[A-Za-z_][A-Za-z0-9_]*``.
    """
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name) or "system"
    if ident[0].isdigit():
        ident = "_" + ident
    return ident


_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if inline"
    " int long register restrict return short signed sizeof static struct switch typedef union unsigned"
    " void volatile while _Bool _Complex _Imaginary".split()
)


def _check_name(name: str, naming: Naming = CLI) -> None:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name in _C_KEYWORDS or keyword.iskeyword(name):
        shown = f"--name {name!r}" if naming.cli else f"name={name!r}"
        raise UsageError(f"{shown}: expected an identifier such as pendubot (letters, digits, _)")


def _c_qdot(law: _Law, name: str, pr: _CPrinter) -> list[str]:
    """``<name>_mass(q, Mq)`` (the law's own ``Mq`` block) and ``<name>_u_qdot(q, qdot, u)``."""
    n = law.n
    reps, reduced, used = _mass_cse(law)
    out = ["", f"void {name}_mass(const double q[{n}], double Mq[{n * n}])", "{"]
    for i, (qs, nm) in enumerate(zip(law.q, law.names, strict=True)):
        if qs in used:
            out.append(f"    const double {qs} = q[{i}]; /* {comment_text(nm, Lang.C)} */")
    if not any(qs in used for qs in law.q):
        out.append("    (void)q; /* M is constant */")
    for sym, e in reps:
        out.append(f"    const double {sym} = {pr.doprint(e)};")
    for idx, e in enumerate(reduced):
        out.append(f"    Mq[{idx}] = {pr.doprint(e)};")
    out += [
        "}",
        "",
        f"int {name}_u_qdot(const double q[{n}], const double qdot[{n}], double u[{law.m}])",
        "{",
        f"    double Mq[{n * n}], p[{n}], s;",
        "    int i, k;",
        f"    {name}_mass(q, Mq);",
        f"    for (i = 0; i < {n}; ++i) {{",
        "        s = 0.0;",
        f"        for (k = 0; k < {n}; ++k) s += Mq[i * {n} + k] * qdot[k];",
        "        p[i] = s;",
        "    }",
        f"    return {name}_u(q, p, u); /* the status of {name}_u */",
        "}",
    ]
    return out


def _c_source(law: _Law, head: list[str], name: str, domain: LawDomain) -> tuple[str, str, int]:
    reps, reduced = _cse(law)
    pr = _CPrinter()
    n, m, nz = law.n, law.m, law.nz
    comment = ["/*"] + [f" * {h}".rstrip() for h in head] + [" */"]
    used = _used_symbols(law, reps, reduced)
    body: list[str] = []
    # the law itself; NAME_u (_c_guard) calls it inside the domain
    body.append(f"static void {name}_law(const double q[{n}], const double p[{n}], double u[{m}])")
    body.append("{")
    for i, (qs, nm) in enumerate(zip(law.q, law.names, strict=True)):
        if qs in used:
            body.append(f"    const double {qs} = q[{i}]; /* {comment_text(nm, Lang.C)} */")
    for i, ps in enumerate(law.p):
        if ps in used:
            body.append(f"    const double {ps} = p[{i}];")
    decl = []
    for b in law.blocks:
        size = max(1, int(np.prod(b.shape)))
        decl.append(f"{b.name}[{size}]")
    body.append("    double " + ", ".join(decl) + ";")
    body.append(f"    double A[{n * n}], a[{n}], dH[{n}], w[{n}], dHd[{n}], b[{n}], inner[{n}], GtG[{m * m}], r[{m}];")
    body.append("    double s;")
    body.append("    int i, j, k;")
    body.append("    /* the model terms, common subexpressions shared */")
    for sym, e in reps:
        body.append(f"    const double {sym} = {pr.doprint(e)};")
    k = 0
    for blk in law.blocks:
        cname = blk.name
        for idx, e in enumerate(reduced[k : k + len(blk.entries)]):
            body.append(f"    {cname}[{idx}] = {pr.doprint(e)};")
        k += len(blk.entries)
        if not blk.entries:
            body.append(f"    {cname}[0] = 0.0; /* empty */")
    nn = n * n
    body += [
        "    /* a = M^-1 p */",
        f"    for (i = 0; i < {nn}; ++i) A[i] = Mq[i];",
        f"    for (i = 0; i < {n}; ++i) a[i] = p[i];",
        f"    {name}_solve({n}, A, a);",
        "    /* dH = grad_q H = grad V - 1/2 a^T (dM/dq_j) a */",
        f"    for (j = 0; j < {n}; ++j) {{",
        "        s = 0.0;",
        f"        for (i = 0; i < {n}; ++i)",
        f"            for (k = 0; k < {n}; ++k)",
        f"                s += a[i] * dM[j * {nn} + i * {n} + k] * a[k];",
        "        dH[j] = gradV[j] - 0.5 * s;",
        "    }",
    ]
    if law.md_inverse:
        body += [
            "    /* w = M_d^-1 p */",
            f"    for (i = 0; i < {n}; ++i) {{",
            "        s = 0.0;",
            f"        for (k = 0; k < {n}; ++k) s += Mdx[i * {n} + k] * p[k];",
            "        w[i] = s;",
            "    }",
            "    /* dHd = grad_q H_d = 1/2 p^T (dM_d^-1/dq_j) p + grad V_dh */",
            f"    for (j = 0; j < {n}; ++j) {{",
            "        s = 0.0;",
            f"        for (i = 0; i < {n}; ++i)",
            f"            for (k = 0; k < {n}; ++k)",
            f"                s += p[i] * dMdx[j * {nn} + i * {n} + k] * p[k];",
            "        dHd[j] = 0.5 * s;",
            "    }",
        ]
    else:
        body += [
            "    /* w = M_d^-1 p */",
            f"    for (i = 0; i < {nn}; ++i) A[i] = Mdx[i];",
            f"    for (i = 0; i < {n}; ++i) w[i] = p[i];",
            f"    {name}_solve({n}, A, w);",
            "    /* dHd = grad_q H_d = -1/2 w^T (dM_d/dq_j) w + grad V_dh */",
            f"    for (j = 0; j < {n}; ++j) {{",
            "        s = 0.0;",
            f"        for (i = 0; i < {n}; ++i)",
            f"            for (k = 0; k < {n}; ++k)",
            f"                s += w[i] * dMdx[j * {nn} + i * {n} + k] * w[k];",
            "        dHd[j] = -0.5 * s;",
            "    }",
        ]
    if nz:
        body += [
            f"    for (i = 0; i < {nz}; ++i)",
            f"        for (j = 0; j < {n}; ++j)",
            f"            dHd[j] += {name}_K[i] * (z[i] - {name}_z_star[i]) * gz[i * {n} + j];",
        ]
    body += [
        "    /* b = M^-1 dHd */",
        f"    for (i = 0; i < {nn}; ++i) A[i] = Mq[i];",
        f"    for (i = 0; i < {n}; ++i) b[i] = dHd[i];",
        f"    {name}_solve({n}, A, b);",
    ]
    if law.md_inverse:
        body += [
            "    /* inner = dH - M_d b, with M_d b = (M_d^-1)^-1 b by a solve */",
            f"    for (i = 0; i < {nn}; ++i) A[i] = Mdx[i];",
            f"    {name}_solve({n}, A, b);",
            f"    for (i = 0; i < {n}; ++i) inner[i] = dH[i] - b[i];",
        ]
    else:
        body += [
            "    /* inner = dH - M_d b */",
            f"    for (i = 0; i < {n}; ++i) {{",
            "        s = 0.0;",
            f"        for (k = 0; k < {n}; ++k) s += Mdx[i * {n} + k] * b[k];",
            "        inner[i] = dH[i] - s;",
            "    }",
        ]
    if law.has_j2:
        body += [
            "    /* inner += J2 w */",
            f"    for (i = 0; i < {n}; ++i)",
            f"        for (k = 0; k < {n}; ++k)",
            f"            inner[i] += J2[i * {n} + k] * w[k];",
        ]
    body += [
        "    /* u = (G^T G)^-1 G^T inner - Kv G^T w - C (q - q_d) */",
        f"    for (i = 0; i < {m}; ++i) {{",
        f"        for (j = 0; j < {m}; ++j) {{",
        "            s = 0.0;",
        f"            for (k = 0; k < {n}; ++k) s += G[k * {m} + i] * G[k * {m} + j];",
        f"            GtG[i * {m} + j] = s;",
        "        }",
        "        s = 0.0;",
        f"        for (k = 0; k < {n}; ++k) s += G[k * {m} + i] * inner[k];",
        "        r[i] = s;",
        "    }",
        f"    {name}_solve({m}, GtG, r);",
        f"    for (i = 0; i < {m}; ++i) {{",
        "        s = r[i];",
        f"        for (j = 0; j < {m}; ++j) {{",
        "            double gw = 0.0;",
        f"            for (k = 0; k < {n}; ++k) gw += G[k * {m} + j] * w[k];",
        f"            s -= {name}_Kv[i * {m} + j] * gw;",
        "        }",
        f"        for (k = 0; k < {n}; ++k) s -= {name}_C[i * {n} + k] * (q[k] - {name}_q_d[k]);",
        "        u[i] = s;",
        "    }",
        "}",
    ]
    consts = [
        *_c_domain_consts(domain, name, n),
        "/* the gain of each invariant z_i (invariants sharing a gain name share its value) */",
        f"const double {name}_K[{max(nz, 1)}] = {_c_array(law.K)};",
        f"const double {name}_q_d[{n}] = {_c_array(law.qd)};",
        "/* z_i(q_d) */",
        f"const double {name}_z_star[{max(nz, 1)}] = {_c_array(law.z_star)};",
        "/* Kv, m x m row-major */",
        f"const double {name}_Kv[{m * m}] = {_c_array(law.Kv.reshape(-1).tolist())};",
        "/* the exactness correction C, m x n row-major (zero when not corrected) */",
        f"const double {name}_C[{m * n}] = {_c_array(law.C.reshape(-1).tolist())};",
    ]
    src = "\n".join(
        comment
        + [
            "",
            f"/* Self-contained C99: only math.h, no allocation. {name}_u computes the law from (q, p),",
            f"   {name}_u_qdot from (q, qdot) with p = M(q) qdot ({name}_mass: the nominal M);",
            "   the declarations are in the header written beside this file (-o OUT.c: OUT.h). */",
            "#include <math.h>",
            "",
            *(f"#define {name.upper()}_{v} {k}" for k, v in C_STATUS.items()),
            "",
        ]
        + consts
        + ["", _C_SOLVE.format(name=name)]
        + body
        + ["", "", *_c_guard(name, n, m)]  # before NAME_mass and NAME_u_qdot, which calls it (C99 needs it declared first)
        + _c_qdot(law, name, pr)
    ) + "\n"
    guard = f"{name.upper()}_U_H"
    hdr = "\n".join(
        comment
        + [
            f"#ifndef {guard}",
            f"#define {guard}",
            "",
            f"/* n = {n} coordinates ({comment_text(', '.join(law.names), Lang.C)}), m = {m} inputs */",
            f"#define {name.upper()}_N {n}",
            f"#define {name.upper()}_M {m}",
            "",
            "#ifdef __cplusplus",
            'extern "C" {',
            "#endif",
            "",
            f"extern const double {name}_K[{max(nz, 1)}];",
            f"extern const double {name}_q_d[{n}];",
            f"extern const double {name}_z_star[{max(nz, 1)}];",
            f"extern const double {name}_Kv[{m * m}];",
            f"extern const double {name}_C[{m * n}];",
            "",
            *_c_header_u(name, n, m),
            "",
            f"/* M(q): the nominal inertia matrix of the law, {n} x {n} row-major, written to Mq. */",
            f"void {name}_mass(const double q[{n}], double Mq[{n * n}]);",
            "",
            "/* u(q, M(q) qdot): q the coordinates, qdot their time derivatives (encoder readings);",
            f"   returns the status of {name}_u. */",
            f"int {name}_u_qdot(const double q[{n}], const double qdot[{n}], double u[{m}]);",
            "",
            "#ifdef __cplusplus",
            "}",
            "#endif",
            "",
            f"#endif /* {guard} */",
        ]
    ) + "\n"
    return src, hdr, len(reps)


# ---------------------------------------------------------------------------
# The law's domain: a header section and the guard of each export
# ---------------------------------------------------------------------------

#: Status codes of the C export's ``NAME_u`` (documented in its header comment).
C_STATUS = {0: "OK", 1: "OUTSIDE_DOMAIN", 2: "NOT_FINITE"}


def domain_header(domain: LawDomain, lang: Lang, name: str) -> list[str]:
    """The header section on the law's domain (docs/method.md, "The law's domain"), wrapped like :func:`header_lines`.

    Parameters
    ----------
    domain
        The box (:func:`idapbc_cli.analysis.domain.law_domain`).
    lang
        The target language: it says how the code refuses q outside the box.
    name
        The C identifier prefix.

    Returns
    -------
    list of str
        Lines without comment markers.
    """
    from ..analysis.domain import BoxStatus, box_text

    lines = [f"law's domain (the box around q_d in which u is defined): {box_text(domain)}"]
    for a in domain.axes:
        for side, b in (("below", a.lo), ("above", a.hi)):
            if b.found:
                why = "; ".join(r.describe for r in b.reasons[:2]) + (f" (+{len(b.reasons) - 2} more)" if len(b.reasons) > 2 else "")
                lines.append(f"law's domain, {a.coordinate} {side} q_d: {b.exact or _fmt(b.value or 0.0)}: {why}")
    status = {BoxStatus.CLEAN: "clean", BoxStatus.SHRUNK: f"shrunk about q_d by {domain.box_scale:.4g}", BoxStatus.UNRESOLVED: "not clean"}
    lines.append(
        f"law's domain found along each axis to q_d +- {domain.scan_range:.4g} and sampled in the box ({domain.box_samples}"
        f" points, {status[domain.box_status]}): off-axis singularities between the samples are not excluded"
    )
    if lang is Lang.PYTHON:
        lines.append("outside the law's domain: u(q, p) raises OutsideDomainError (a ValueError), also where its value is not finite")
    elif lang is Lang.C:
        lines.append(
            f"outside the law's domain: {name}_u returns a status: 0 ({name.upper()}_OK) inside the box;"
            f" 1 ({name.upper()}_OUTSIDE_DOMAIN) when q is outside the box or not a number; 2 ({name.upper()}_NOT_FINITE)"
            " when the value is not finite (an off-axis singularity); u is written only with status 0"
        )
    out: list[str] = []
    for line in lines:
        out += textwrap.wrap(comment_text(line, lang), 96, subsequent_indent="    ", break_long_words=False, break_on_hyphens=False) or [""]
    return out


def _py_float(v: float) -> str:
    return "numpy.inf" if v == math.inf else "-numpy.inf" if v == -math.inf else repr(float(v))


def _py_domain(domain: LawDomain) -> list[str]:
    """The Python export's lines before ``u``: the domain's box, ``OutsideDomainError`` and ``_check_domain``."""
    lo, hi = zip(*domain.box(), strict=True) if domain.axes else ((), ())
    return [
        "#: The box around Q_D in which u is defined (-inf/inf: no edge found); see the header comment.",
        f"DOMAIN_LO = numpy.array([{', '.join(_py_float(v) for v in lo)}], dtype=float)",
        f"DOMAIN_HI = numpy.array([{', '.join(_py_float(v) for v in hi)}], dtype=float)",
        f"DOMAIN = {domain.description!r}",
        "",
        "",
        "class OutsideDomainError(ValueError):",
        '    """q is outside the box in which the law is defined (DOMAIN_LO < q < DOMAIN_HI), or u is not finite."""',
        "",
        "",
        "def _check_domain(q):",
        "    for i in range(N):",
        "        if not DOMAIN_LO[i] < q[i] < DOMAIN_HI[i]:",
        "            raise OutsideDomainError(",
        '                f"{COORDINATES[i]} = {float(q[i])!r} is outside the law\'s domain"',
        '                f" {float(DOMAIN_LO[i])!r} < {COORDINATES[i]} < {float(DOMAIN_HI[i])!r} ({DOMAIN})"',
        "            )",
    ]


def _c_domain_consts(domain: LawDomain, name: str, n: int) -> list[str]:
    """The C export's box constants ``NAME_domain_lo`` and ``NAME_domain_hi``."""

    def c(v: float) -> str:
        return "HUGE_VAL" if v == math.inf else "-HUGE_VAL" if v == -math.inf else _c_double(v)

    lo, hi = zip(*domain.box(), strict=True)
    return [
        "/* the box in which the law is defined: lo < q < hi (HUGE_VAL: no edge found) */",
        f"const double {name}_domain_lo[{n}] = {{{', '.join(c(v) for v in lo)}}};",
        f"const double {name}_domain_hi[{n}] = {{{', '.join(c(v) for v in hi)}}};",
    ]


def _c_guard(name: str, n: int, m: int) -> list[str]:
    """``int NAME_u``: the law (``NAME_law``) inside the box, else a status (see :data:`C_STATUS`)."""
    U = name.upper()
    return [
        f"int {name}_u(const double q[{n}], const double p[{n}], double u[{m}])",
        "{",
        f"    double v[{m}];",
        "    int i;",
        f"    for (i = 0; i < {n}; ++i)",
        f"        if (!({name}_domain_lo[i] < q[i] && q[i] < {name}_domain_hi[i]))",
        f"            return {U}_OUTSIDE_DOMAIN;",
        f"    {name}_law(q, p, v);",
        f"    for (i = 0; i < {m}; ++i)",
        "        if (!isfinite(v[i]))",
        f"            return {U}_NOT_FINITE;",
        f"    for (i = 0; i < {m}; ++i)",
        "        u[i] = v[i];",
        f"    return {U}_OK;",
        "}",
    ]


def _c_header_u(name: str, n: int, m: int) -> list[str]:
    """The header's status codes, box constants and declaration of ``int NAME_u``."""
    U = name.upper()
    out = [f"/* status of {name}_u: 0 inside the law's domain; 1 q outside it or not a number; 2 u not finite */"]
    for k, v in C_STATUS.items():
        out += [f"#ifndef {U}_{v}", f"#define {U}_{v} {k}", "#endif"]
    return out + [
        f"extern const double {name}_domain_lo[{n}];",
        f"extern const double {name}_domain_hi[{n}];",
        "",
        "/* u(q, p): q the coordinates, p the momenta M(q) q'; writes the m inputs to u and returns 0, or",
        f"   returns {U}_OUTSIDE_DOMAIN or {U}_NOT_FINITE and leaves u alone. */",
        f"int {name}_u(const double q[{n}], const double p[{n}], double u[{m}]);",
    ]


# ---------------------------------------------------------------------------
# LaTeX
# ---------------------------------------------------------------------------


def _latex(law: _Law, head: list[str], system: System, gains: Mapping[str, float], corrected: bool) -> str:
    names = {qs: sp.Symbol(nm) for qs, nm in zip(law.q, law.names, strict=True)}
    names |= {ps: sp.Symbol(f"p_{{{i + 1}}}") for i, ps in enumerate(law.p)}

    def tex(e: Any) -> str:
        return sp.latex(e.xreplace(names))

    def number(v: float) -> sp.Expr:
        # integers as such, other floats with every digit that makes them round-trip
        return sp.Integer(int(v)) if v == int(v) else sp.Float(repr(float(v)), 17)

    def num(v: float) -> str:
        return sp.latex(number(v))

    def mat(a: FloatArray) -> str:
        return sp.latex(sp.Matrix([[number(x) for x in row] for row in a.tolist()]))

    terms = []
    for inv, z, zstar in zip(system.invariants, law.zs, law.z_star_exact, strict=True):
        terms.append(f"\\frac{{{num(gains[inv.gain])}}}{{2}} \\left({tex(z - zstar)}\\right)^{{2}}")
    law_line = (
        "u &= \\left(G^\\top G\\right)^{-1} G^\\top \\left(\\nabla_q H - M_d M^{-1} \\nabla_q H_d"
        + (" + J_2 M_d^{-1} p" if law.has_j2 else "")
        + "\\right) - K_v G^\\top M_d^{-1} p"
        + (" - C\\,(q - q_d)" if corrected else "")
    )
    md_name = "M_d^{-1}(q)" if law.md_inverse else "M_d(q)"
    lines = [f"% {h}" if h else "%" for h in head]
    lines += [
        "\\begin{align}",
        law_line + ", \\\\",
        "H &= \\tfrac{1}{2} p^\\top M^{-1}(q)\\, p + V(q), \\qquad"
        " H_d = \\tfrac{1}{2} p^\\top M_d^{-1}(q)\\, p + V_{dh}(q), \\\\",
        f"M(q) &= {tex(law.M)}, \\\\",
        f"V(q) &= {tex(law.V)}, \\\\",
        f"G(q) &= {tex(law.G)}, \\\\",
        f"{md_name} &= {tex(law.Md_x)}, \\\\",
        "V_{dh}(q) &= " + (" + ".join(terms) if terms else "0") + ", \\\\",
    ]
    if law.J2 is not None:
        lines.append(f"J_2(q, p) &= {tex(law.J2)}, \\\\")
    tail = f"K_v &= {mat(law.Kv)}, \\qquad q_d = {mat(np.array(law.qd).reshape(-1, 1))}"
    if corrected:
        tail += f", \\qquad C = {mat(law.C)}"
    lines += [tail + ".", "\\end{align}", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------


def generate_controller(
    system: System,
    gains: Mapping[str, float],
    *,
    Kv: Any = None,
    correction: Any = None,
    lang: Lang = Lang.PYTHON,
    name: str | None = None,
    naming: Naming = CLI,
) -> ControllerCode:
    """Export the control law of ``system`` at ``gains`` as code (``naming``: how messages
    name ``--gain``, ``--set`` and ``--name``; :mod:`idapbc_cli.base.naming`).

    Parameters
    ----------
    system
        A built system without free parameters.
    gains
        Gain name to value, one per gain of the file (see :func:`default_gains`).
    Kv
        Damping gain (m x m array); None: the file's, else identity.
    correction
        The exactness correction: a :class:`idapbc_cli.analysis.correction.Correction`
        (e.g. from :func:`idapbc_cli.analysis.correction.correction_for`), or a C matrix
        (m x n, float array or sympy matrix, judged as given): the law becomes
        ``u - C (q - q_d)`` and the header says "corrected: yes".  None: no
        correction.
    lang
        Python module, C99 file (plus header) or LaTeX equations.
    name
        Identifier prefix of the C symbols (``<name>_u``); default: the system
        name made a C identifier.

    Returns
    -------
    ControllerCode
        The text and what is folded into it.  A fail verdict is data: the caller
        decides (``--allow-fail``).

    Raises
    ------
    UsageError
        Unknown, missing or non-positive gains, free parameters, a bad name or
        a wrongly shaped Kv or C.
    """
    step("export")
    lang = Lang(lang)
    n, m = system.n, system.m
    if name is None:
        name = c_identifier(system.name)
        if keyword.iskeyword(name) or name in _C_KEYWORDS:
            name += "_"
    _check_name(name, naming)
    _require_names(system)
    _require_numbers(system, naming=naming)
    g = _gain_vector(system, gains, naming)
    Kv_arr = _float_matrix(Kv, m, m, "Kv") if Kv is not None else None
    if Kv_arr is not None and not np.max(np.abs(Kv_arr)) <= MAX_GAIN:
        raise UsageError(f"Kv: an entry is out of range (the limit is {MAX_GAIN:.0e}, as for the gains)")
    sys_k = _with_kv(system, Kv_arr)
    Kv_used = _kv_values(sys_k)
    corr: Correction | None = None
    C: FloatArray | None = None
    if isinstance(correction, Correction):
        corr = correction
        C = _float_matrix(corr.C, m, n, "correction C")
    elif correction is not None:
        C = _float_matrix(correction, m, n, "correction C")
        exact_C = correction if isinstance(correction, sp.MatrixBase) else C
        corr = validate_correction(condition_matrices(sys_k), exact_C, with_target=False)
    law = _build_law(sys_k, g, Kv_used, C if C is not None else np.zeros((m, n)))
    verdict, res, res_c = _law_check(sys_k, g, corr)
    domain = res.domain if res.domain is not None else law_domain(sys_k)
    sha = _sha256(system.spec.path)
    more = [*bench_lines(sys_k, g, Kv_used, corr, res, res_c), *domain_header(domain, lang, name)]
    head = header_lines(sys_k, sha, g, Kv_used, C, verdict, lang, more)
    header: str | None = None
    if lang is Lang.PYTHON:
        source, ncse = _python(law, head, sys_k, sha, g, C is not None, verdict, domain)
    elif lang is Lang.C:
        source, header, ncse = _c_source(law, head, name, domain)
    else:
        source, ncse = _latex(law, head, sys_k, g, C is not None), 0
    return ControllerCode(
        lang=lang,
        name=name,
        system=system.name,
        source=source,
        header=header,
        gains=g,
        Kv=tuple(tuple(float(x) for x in row) for row in Kv_used.tolist()),
        correction=None if C is None else tuple(tuple(float(x) for x in row) for row in C.tolist()),
        sha256=sha,
        verdict=verdict,
        shared_subexpressions=ncse,
        domain=domain,
    )


def controller(
    system: System,
    gains: Mapping[str, float] | None = None,
    *,
    lang: Lang | str = Lang.PYTHON,
    correct: bool = False,
    Kv: Any = None,
    name: str | None = None,
    deadline: float | None = 60.0,
    kv: Any = None,
) -> ControllerCode:
    """The API of ``idapbc controller``: export the law of ``system`` (``ip.controller``).

    Parameters
    ----------
    system
        A built system without free parameters.
    gains
        Gain name to value; None: as the command does (the file's, else the probe;
        with ``correct``, the corrected design's probe).
    lang
        ``"python"``, ``"c"`` or ``"latex"``.
    correct
        Apply the exactness correction (the file's ``correction:`` C, else the
        minimum-norm C; docs/method.md, "The exactness correction").
    Kv, name
        As in :func:`generate_controller`.
    kv
        The damping gain as ``ip.check`` takes it (a number, a matrix, or text
        ``"2,0;0,3"``), validated by :func:`idapbc_cli.gains.damping_matrix`.
    deadline
        Seconds the whole export may take (default 60, as the command's
        ``--deadline``); None or 0: no deadline (:mod:`idapbc_cli.base.deadline`).

    Returns
    -------
    ControllerCode
        Its ``verdict`` decides whether a caller should refuse (``exportable``).

    Raises
    ------
    DeadlineExpired
        When the deadline ran out (naming the step).
    """
    from ..base.deadline import check_deadline, run
    from ..model.gains import with_damping

    seconds = check_deadline(deadline, "deadline=")
    if not isinstance(system, System):
        raise UsageError(f"system: expected a System (ip.load, System.from_sympy), got {type(system).__name__}")
    if lang not in {x.value for x in Lang}:
        raise UsageError(f"lang: expected 'python', 'c' or 'latex', got {lang!r}")
    if gains is not None and not isinstance(gains, Mapping):
        raise UsageError(f"gains: expected a mapping of name to value (a dict), got {type(gains).__name__}")
    for g, v in (gains or {}).items():
        if g not in system.gain_names:
            raise UsageError(f"gains: expected the gains of {system.name} ({', '.join(system.gain_names)}), got {g!r}")
        if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
            raise UsageError(f"gains[{g!r}]: expected a number, got {v!r}")
    if name is not None and not isinstance(name, str):
        raise UsageError(f"name: expected an identifier such as pendubot (text), got {name!r}")
    if not isinstance(correct, bool):
        raise UsageError(f"correct: expected True or False, got {correct!r}")
    system = with_damping(system, kv, "kv=")

    def work() -> ControllerCode:
        corr = file_correction(system, force=correct, naming=API)
        chosen = default_gains(system, {}, correction=corr, naming=API) if gains is None else gains
        return generate_controller(system, chosen, Kv=Kv, correction=corr, lang=Lang(lang), name=name, naming=API)

    return run(work, seconds)


def file_correction(system: System, *, force: bool = False, naming: Naming = CLI) -> Correction | None:
    """:func:`idapbc_cli.analysis.correction.correction_for` at the system's q_d (None: no correction asked).

    Raises
    ------
    UsageError
        When free parameters remain, a model check fails, or no C exists for this M_d.
    SpecError
        When the file's explicit C is invalid, or its ``min-norm`` finds no C (located).
    """
    if system.correction_spec is None and not force:
        return None
    _require_numbers(system, naming=naming)
    # C is built from the model at q_d: as check --correct does, only for a model that passes its checks
    from ..analysis.model_checks import CheckStatus, run_checks

    # (the file's own C is judged below, located at its key)
    failed = next((c for c in run_checks(system) if c.status is CheckStatus.FAIL and c.id != "correction"), None)
    if failed is not None:
        raise UsageError(f"{system.spec.path}: cannot correct: model check '{failed.id}' failed: {failed.detail}")
    corr = correction_for(system, condition_matrices(system), force=force)
    if corr is not None and not corr.exists:
        if system.spec.correction_pos is not None:
            raise SpecError([Problem(f"correction: min-norm: {corr.reason}", system.spec.correction_pos)])
        raise UsageError(f"{system.spec.path}: cannot correct: {corr.reason}")
    return corr


def header_path(out: Path, inputs: Sequence[Path] = ()) -> Path:
    """Where the C header goes for ``-o OUT``: ``OUT`` with its suffix replaced by ``.h``.

    Nothing is ever written beside a non-regular output: the paths are checked
    before anything is written, so a refusal leaves no file behind.

    Parameters
    ----------
    out
        The ``-o`` path of the C file.
    inputs
        The files the command reads (the header may not replace one).

    Returns
    -------
    Path
        ``OUT.h`` for ``OUT.c`` (or for ``OUT`` without a suffix).

    Raises
    ------
    UsageError
        When ``out`` ends in ``.h``; when ``out`` exists and is not a regular
        file (``/dev/null``, ``/dev/stdout``, a pipe); when ``OUT.h`` exists and is
        not a regular file, or is ``out`` or an input.
    """
    if out.suffix == ".h":
        raise UsageError(f"-o {out}: name the C file (e.g. {out.with_suffix('.c')}); its header is written beside it")
    hpath = out.with_suffix(".h")
    for path in (out, hpath):
        try:
            st = os.stat(path)  # follows links, as the writer does
        except FileNotFoundError:
            continue
        except OSError as exc:
            raise UsageError(f"-o {out}: {path}: {exc.strerror}") from None
        if stat.S_ISREG(st.st_mode):
            continue
        if path == out:
            raise UsageError(
                f"-o {out}: not a regular file; --lang c also writes the header {hpath} beside the C file,"
                " so -o must name a regular file (leave out -o to print the C file alone)"
            )
        raise UsageError(f"-o {out}: the header {hpath} exists and is not a regular file")
    target = os.path.realpath(hpath)  # where the writer would put it (links followed)
    for other, what in [(out, "the C file itself"), *((p, f"the input {p}") for p in inputs)]:
        if os.path.realpath(other) == target:
            raise UsageError(f"-o {out}: the header {hpath} is {what}")
    return hpath


__all__ = [
    "ControllerCode",
    "CorrectedLinearization",
    "Lang",
    "LawVerdict",
    "c_identifier",
    "comment_text",
    "controller",
    "default_gains",
    "file_correction",
    "generate_controller",
    "domain_header",
    "header_lines",
    "bench_lines",
    "header_path",
    "law_verdict",
    "units_lines",
]
