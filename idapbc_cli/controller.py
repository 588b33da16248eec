"""``idapbc controller``: the control law as code a user can run (Python, C99, LaTeX).

This module owns the export of the complete law that :mod:`idapbc_cli.simulate`
integrates, at fixed gains::

    u(q, p) = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p)
              - Kv G^T M_d^-1 p - C (q - q_d)

with ``H = 1/2 p^T M^-1 p + V``, ``H_d = 1/2 p^T M_d^-1 p + V_dh`` and
``V_dh = sum_i k_i/2 (z_i - z_i*)^2`` (7).  ``C`` is the optional constant
exactness correction (zero when none is given).

How the code is built
    The parameters are substituted exactly; the entries of ``M``, ``dM/dq_j``,
    ``M_d`` (or ``M_d^-1``, whichever the file gives) and its derivatives,
    ``grad V``, ``G``, the invariants, their gradients and ``J2`` become one
    list of sympy expressions, whose common subexpressions are shared
    (``sympy.cse``) and which are printed by sympy's code printers (never by
    formatting file text).  The rest of the law is assembled numerically at run
    time with small linear solves, so no closed-form ``M^-1`` or ``M_d^-1`` is
    ever formed.  The gains, ``Kv``, ``q_d``, ``z_i*`` and ``C`` are constants
    of the generated code.

Every output opens with a comment naming the system, the sha256 of its file,
the gains, ``Kv``, whether the law is corrected, and the verdict of ``check``
at exactly these gains (:func:`law_verdict`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import keyword
import re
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

from . import __version__
from .check import CheckOptions, CheckResult, Verdict, check_system
from .closed_loop import Stability
from .condition import condition_matrices
from .correction import (
    Correction,
    CorrectionAnalysis,
    corrected_linearization,
    correction_for,
    validate_correction,
)
from .errors import Problem, SpecError, UsageError
from .model import System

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
        design's (:func:`idapbc_cli.check.check_corrected`).
    reason : str
        ``check``'s sentence for the uncorrected law at these gains.
    check_verdict : Verdict
        ``check``'s verdict for the uncorrected law at these gains.
    corrected : CorrectedLinearization or None
        The corrected linearization, when a correction is given.
    corrected_reason : str or None
        The sentence of the corrected verdict (:func:`idapbc_cli.render_correction.corrected_reason`).
    """

    verdict: Verdict
    reason: str
    check_verdict: Verdict
    corrected: CorrectedLinearization | None = None
    corrected_reason: str | None = None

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

    @property
    def corrected(self) -> bool:
        """Whether the law carries a correction C."""
        return self.correction is not None

    @property
    def exportable(self) -> bool:
        """False when the verdict is fail (exporting then needs ``--allow-fail``)."""
        return self.verdict.verdict is not Verdict.FAIL


# ---------------------------------------------------------------------------
# Gains, Kv, correction: validated inputs
# ---------------------------------------------------------------------------


def default_gains(
    system: System, gain_args: Mapping[str, str], *, correction: Correction | None = None
) -> dict[str, float]:
    """The gains to export: ``--gain`` values, else the file's ``gains:``, else the probe of ``check``.

    With a correction, the probe is the corrected design's, from check's one
    pipeline (:func:`idapbc_cli.check.check_corrected`: twice each corrected
    lower bound, 1 where it is 0; several gains: twice the corrected LMI's gains).

    Parameters
    ----------
    system
        A built system.
    gain_args
        ``--gain NAME=VALUE`` pairs (expression text).

    Returns
    -------
    dict of str to float
        One value per gain name.

    Raises
    ------
    UsageError
        When no gains can be found (e.g. no gain satisfies (8)).
    """
    _require_numbers(system)
    res = check_system(system, CheckOptions(gains=dict(gain_args)))
    if res.given_gains is not None:
        return dict(res.given_gains)
    if correction is not None and res.matrices is not None:
        from .check import check_corrected

        res_c = check_corrected(system, res.matrices, correction, CheckOptions(gains=dict(gain_args)), checks=res.checks)
        probe = dict(res_c.linearization.gains) if res_c.linearization is not None else None
        if probe is None:
            raise UsageError(
                f"{system.spec.path}: no gains to export: condition (8) with beta_C has no verified solution;"
                " give --gain NAME=VALUE"
            )
        return probe
    if res.linearization is not None:
        return dict(res.linearization.gains)
    raise UsageError(f"{system.spec.path}: no gains to export ({res.reason}); give --gain NAME=VALUE")


def _require_numbers(system: System) -> None:
    if system.free:
        raise UsageError(f"cannot export with free parameters {', '.join(map(str, system.free))}: give values with --set")


def _gain_vector(system: System, gains: Mapping[str, float]) -> dict[str, float]:
    unknown = [g for g in gains if g not in system.gain_names]
    if unknown:
        raise UsageError(
            f"--gain {unknown[0]}: unknown gain '{unknown[0]}' (gains of {system.name}: {', '.join(system.gain_names)})"
        )
    missing = [g for g in system.gain_names if g not in gains]
    if missing:
        raise UsageError(f"no value for gain(s) {', '.join(missing)}: give --gain NAME=VALUE or gains: in the file")
    out: dict[str, float] = {}
    for g in system.gain_names:
        v = float(gains[g])
        if not (np.isfinite(v) and v > 0):
            raise UsageError(f"gain {g} = {v!r}: the gains k_i of V_dh (7) must be positive")
        out[g] = v
    return out


def _float_matrix(a: Any, rows: int, cols: int, what: str) -> FloatArray:
    if isinstance(a, sp.MatrixBase):
        arr = np.array(a.evalf(30).tolist(), dtype=float)
    else:
        arr = np.array(a, dtype=float)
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
        :func:`idapbc_cli.check.check_corrected` (docs/method.md, "The
        exactness correction"), the pipeline ``check --correct`` uses.

    Returns
    -------
    (LawVerdict, CheckResult)
        The verdict for the header, and the full check result (uncorrected law).
    """
    res = check_system(system, CheckOptions(gains={g: _gain_text(v) for g, v in gains.items()}))
    if correction is None:
        return LawVerdict(res.verdict, res.reason, res.verdict), res
    cm = res.matrices
    if cm is None or cm.symbolic:
        return LawVerdict(res.verdict, res.reason, res.verdict, None), res
    from .check import check_corrected

    res_c = check_corrected(system, cm, correction, CheckOptions(gains={g: _gain_text(v) for g, v in gains.items()}), checks=res.checks)
    # The corrected loop at these gains is shown also where (8) with beta_C already decides.
    lc = res_c.linearization or corrected_linearization(cm, correction, gains, _kv_values(system))
    lin = CorrectedLinearization(lc.verdict, lc.max_real_part)
    reason = CorrectionAnalysis(correction, res_c, None).reason
    return LawVerdict(res_c.verdict, res.reason, res.verdict, lin, reason), res


# ---------------------------------------------------------------------------
# The symbolic pieces of the law
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Block:
    """One array of the model evaluated by the generated code (row-major, flat)."""

    name: str
    shape: tuple[int, ...]
    entries: tuple[sp.Expr, ...]


@dataclass(frozen=True)
class _Law:
    n: int
    m: int
    nz: int
    md_inverse: bool
    has_j2: bool
    blocks: tuple[_Block, ...]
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
    n, m = s.n, s.m
    # Fresh symbols: the generated code never uses a name from the file.
    qs = tuple(sp.Symbol(f"q_{i + 1}", real=True) for i in range(n))
    ps = tuple(sp.Symbol(f"p_{i + 1}", real=True) for i in range(n))
    ren = dict(zip(s.q, qs, strict=True)) | dict(zip(s.p, ps, strict=True))

    def g(e: Any) -> Any:
        return e.xreplace(pv).xreplace(ren)

    Mq = sp.Matrix(g(s.M))
    md_inverse = s.Md_inv is not None
    Md_x = sp.Matrix(g(s.Md_inv if md_inverse else s.Md))
    V = g(s.V)
    G = sp.Matrix(g(s.G))
    zs = tuple(g(inv.expr) for inv in s.invariants)
    J2 = sp.Matrix(g(s.J2)) if s.J2 is not None else None

    def flat(Mx: sp.Matrix) -> tuple[sp.Expr, ...]:
        return tuple(_rewrite(e) for e in Mx)

    blocks = [
        _Block("Mq", (n, n), flat(Mq)),
        _Block("dM", (n, n, n), tuple(e for x in qs for e in flat(Mq.diff(x)))),
        _Block("Mdx", (n, n), flat(Md_x)),
        _Block("dMdx", (n, n, n), tuple(e for x in qs for e in flat(Md_x.diff(x)))),
        _Block("gradV", (n,), tuple(_rewrite(sp.diff(V, x)) for x in qs)),
        _Block("G", (n, m), flat(G)),
        _Block("z", (len(zs),), tuple(_rewrite(z) for z in zs)),
        _Block("gz", (len(zs), n), tuple(_rewrite(sp.diff(z, x)) for z in zs for x in qs)),
    ]
    if J2 is not None:
        blocks.append(_Block("J2", (n, n), flat(J2)))
    qd_sub = dict(zip(qs, (g(v) for v in s.qd), strict=True))
    z_star_exact = tuple(z.xreplace(qd_sub) for z in zs)
    z_star = tuple(float(sp.N(z, 30)) for z in z_star_exact)
    qd = s.qd_floats()
    K = tuple(float(gains[inv.gain]) for inv in s.invariants)
    exact_params = {str(k): v for k, v in pv.items()}
    return _Law(
        n, m, len(zs), md_inverse, J2 is not None, tuple(blocks), qs, ps, tuple(str(x) for x in s.q),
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


def _safe(text: str) -> str:
    """One line of untrusted text (a path or a name) for a comment in any target language."""
    return re.sub(r"[\x00-\x1f\x7f]", "?", text).replace("*/", "* /")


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

    Returns
    -------
    list of str
        Lines wrapped at 96 characters, continuations indented by four spaces.
    """
    lines = [
        "idapbc controller: the IDA-PBC control law u(q, p), (3) with V_d = V_dh",
        f"system: {_safe(system.name)}",
        f"file: {_safe(system.spec.path)}",
        f"sha256: {sha if sha is not None else 'unavailable (file not readable)'}",
        "gains: " + ", ".join(f"{k} = {_fmt(v)}" for k, v in gains.items()),
        f"Kv: {_matrix_text(Kv)}",
        (f"corrected: yes, u_C = u - C (q - q_d) with C = {_matrix_text(C)}" if C is not None else "corrected: no"),
    ]
    lines += verdict.lines()
    lines.append(f"generated by idapbc {__version__} (idapbc controller --lang {lang.value}); do not edit")
    out: list[str] = []
    for line in lines:
        out += textwrap.wrap(line, 96, subsequent_indent="    ", break_long_words=False, break_on_hyphens=False) or [""]
    return out


# ---------------------------------------------------------------------------
# Python
# ---------------------------------------------------------------------------


class _PyPrinter(NumPyPrinter):
    """numpy printer; floats keep every digit."""

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": True, "inline": True})


def _py_array(a: FloatArray) -> str:
    return "numpy.array(" + repr(np.asarray(a, dtype=float).tolist()) + ", dtype=float)"


def _python(law: _Law, head: list[str], system: System, sha: str | None, gains: Mapping[str, float], corrected: bool, verdict: LawVerdict) -> tuple[str, int]:
    reps, reduced = _cse(law)
    pr = _PyPrinter()
    n, m = law.n, law.m
    out = [f"# {h}" if h else "#" for h in head]
    out += [
        '"""The IDA-PBC control law u(q, p) exported by idapbc (see the comment above).',
        "",
        "    u = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p)",
        "        - Kv G^T M_d^-1 p - C (q - q_d)",
        "",
        "with H = 1/2 p^T M^-1 p + V and H_d = 1/2 p^T M_d^-1 p + V_dh,",
        "V_dh = sum_i K[i]/2 (z_i - Z_STAR[i])^2.  Only numpy is needed.  The law reads",
        "K, Z_STAR, KV, C and Q_D at every call; the model terms have the parameters",
        "folded in.",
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
            out.append(f"    {qs} = q[{i}]  # {_safe(nm)}")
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
        "    return numpy.linalg.solve(G.T @ G, G.T @ inner) - KV @ (G.T @ w) - C @ (q - Q_D)",
        "",
    ]
    return "\n".join(out), len(reps)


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


def _check_name(name: str) -> None:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name) or name in _C_KEYWORDS or keyword.iskeyword(name):
        raise UsageError(f"--name {name!r}: expected an identifier such as pendubot (letters, digits, _)")


def _c_source(law: _Law, head: list[str], name: str) -> tuple[str, str, int]:
    reps, reduced = _cse(law)
    pr = _CPrinter()
    n, m, nz = law.n, law.m, law.nz
    comment = ["/*"] + [f" * {h}".rstrip() for h in head] + [" */"]
    used = _used_symbols(law, reps, reduced)
    body: list[str] = []
    body.append(f"void {name}_u(const double q[{n}], const double p[{n}], double u[{m}])")
    body.append("{")
    for i, (qs, nm) in enumerate(zip(law.q, law.names, strict=True)):
        if qs in used:
            body.append(f"    const double {qs} = q[{i}]; /* {_safe(nm)} */")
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
            f"/* Self-contained C99: only math.h, no allocation. {name}_u computes the law;",
            "   the declarations are in the header written beside this file (-o OUT.c: OUT.h). */",
            "#include <math.h>",
            "",
        ]
        + consts
        + ["", _C_SOLVE.format(name=name)]
        + body
    ) + "\n"
    guard = f"{name.upper()}_U_H"
    hdr = "\n".join(
        comment
        + [
            f"#ifndef {guard}",
            f"#define {guard}",
            "",
            f"/* n = {n} coordinates ({', '.join(_safe(x) for x in law.names)}), m = {m} inputs */",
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
            "/* u(q, p): q the coordinates, p the momenta M(q) q'; writes the m inputs to u. */",
            f"void {name}_u(const double q[{n}], const double p[{n}], double u[{m}]);",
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
) -> ControllerCode:
    """Export the control law of ``system`` at ``gains`` as code.

    Parameters
    ----------
    system
        A built system without free parameters.
    gains
        Gain name to value, one per gain of the file (see :func:`default_gains`).
    Kv
        Damping gain (m x m array); None: the file's, else identity.
    correction
        The exactness correction: a :class:`idapbc_cli.correction.Correction`
        (e.g. from :func:`idapbc_cli.correction.correction_for`), or a C matrix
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
    lang = Lang(lang)
    n, m = system.n, system.m
    if name is None:
        name = c_identifier(system.name)
        if keyword.iskeyword(name) or name in _C_KEYWORDS:
            name += "_"
    _check_name(name)
    _require_numbers(system)
    g = _gain_vector(system, gains)
    Kv_arr = _float_matrix(Kv, m, m, "Kv") if Kv is not None else None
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
    verdict, _ = law_verdict(sys_k, g, corr)
    sha = _sha256(system.spec.path)
    head = header_lines(sys_k, sha, g, Kv_used, C, verdict, lang)
    header: str | None = None
    if lang is Lang.PYTHON:
        source, ncse = _python(law, head, sys_k, sha, g, C is not None, verdict)
    elif lang is Lang.C:
        source, header, ncse = _c_source(law, head, name)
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
    )


def controller(
    system: System,
    gains: Mapping[str, float] | None = None,
    *,
    lang: Lang | str = Lang.PYTHON,
    correct: bool = False,
    Kv: Any = None,
    name: str | None = None,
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

    Returns
    -------
    ControllerCode
        Its ``verdict`` decides whether a caller should refuse (``exportable``).
    """
    corr = file_correction(system, force=correct)
    if gains is None:
        gains = default_gains(system, {}, correction=corr)
    return generate_controller(system, gains, Kv=Kv, correction=corr, lang=Lang(lang), name=name)


def file_correction(system: System, *, force: bool = False) -> Correction | None:
    """:func:`idapbc_cli.correction.correction_for` at the system's q_d (None: no correction asked).

    Raises
    ------
    UsageError
        When free parameters remain, or no C exists for this M_d.
    SpecError
        When the file's explicit C is invalid, or its ``min-norm`` finds no C (located).
    """
    if system.correction_spec is None and not force:
        return None
    _require_numbers(system)
    corr = correction_for(system, condition_matrices(system), force=force)
    if corr is not None and not corr.exists:
        if system.spec.correction_pos is not None:
            raise SpecError([Problem(f"correction: min-norm: {corr.reason}", system.spec.correction_pos)])
        raise UsageError(f"{system.spec.path}: cannot correct: {corr.reason}")
    return corr


def header_path(out: Path) -> Path:
    """Where the C header goes for ``-o OUT``: ``OUT`` with its suffix replaced by ``.h``.

    Parameters
    ----------
    out
        The ``-o`` path of the C file.

    Returns
    -------
    Path
        ``OUT.h`` for ``OUT.c`` (or for ``OUT`` without a suffix).

    Raises
    ------
    UsageError
        When ``out`` itself ends in ``.h``.
    """
    if out.suffix == ".h":
        raise UsageError(f"-o {out}: name the C file (e.g. {out.with_suffix('.c')}); its header is written beside it")
    return out.with_suffix(".h")


__all__ = [
    "ControllerCode",
    "CorrectedLinearization",
    "Lang",
    "LawVerdict",
    "c_identifier",
    "controller",
    "default_gains",
    "file_correction",
    "generate_controller",
    "header_lines",
    "header_path",
    "law_verdict",
]
