"""Robustness against model error: the perturbed plant under the nominal law.

docs/method.md, "Robustness".  The law (3) (minus
``C (q - q_d)`` when corrected) is built once from the file's nominal parameters,
derived ones included.  The plant it acts on has its own ``M_t``, ``V_t``, ``G_t``
(perturbed physical parameters, derived parameters re-derived from them) and an
actuator that delivers ``Lambda u``, ``Lambda = diag(lambda_1..lambda_m)``.  The law
is fed the momentum it computes from the measured ``q, qdot``: ``p = M_nom(q) qdot``.

In ``(q, qdot)`` the closed loop is ``M_t qddot + C_t qdot + grad V_t = G_t Lambda u(q, M_nom qdot)``.
Its equilibria with ``qdot = 0`` solve ``F(q) = grad V_t(q) - G_t(q) Lambda u0(q) = 0``
with ``u0(q) = u(q, 0)``; at one of them, ``q*``,

``A = [[0, I], [-M_t^-1 K, M_t^-1 G_t Lambda u_p M_nom]]``,
``K = Hess V_t - dG_t[Lambda u0] - G_t Lambda du0/dq``,
``u_p = du/dp(q*, 0) = (G^T G)^-1 G^T J2(q*, 0) M_d^-1 - Kv G^T M_d^-1``

(every matrix at ``q*``; ``dG_t[w]`` has the columns ``dG_t/dq_j w``; the Coriolis
terms are quadratic in ``qdot`` and drop out).  ``u0`` is affine in the gains:
``u0 = a(q) - sum_g k_g b_g(q) - C (q - q_d)``, ``a = G^+ grad V``,
``b_g = G^+ M_d M^-1 sum_{i: gain g} (z_i - z_i*) grad z_i``.

Everything here works on stacks: :func:`closed_loops` takes a population of designs
(gains, ``Kv``, ``C``: ``D`` rows) and samples of the uncertainty box (``S`` rows) and
returns the ``D x S`` linearizations; :func:`worst_max_re` reduces them to the worst
largest real part per design (what a robust tuner maximizes ``-worst`` of).
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
import sympy as sp

from ..base.errors import UsageError
from ..base.exact import as_expr
from ..base.reprs import short_repr
from ..model.expr import numeric_function
from ..model.system import System
from .numeric import AMBIGUOUS_RTOL

__all__ = [
    "ActuatorRange",
    "Box",
    "BoxResult",
    "Design",
    "FRAGILE_THRESHOLD",
    "LoopModel",
    "LoopStack",
    "Margins",
    "ParamMargin",
    "ParamRange",
    "Robustness",
    "box_option",
    "box_points",
    "box_texts",
    "closed_loops",
    "compile_loop",
    "evaluate_box",
    "margins",
    "parse_actuator",
    "parse_perturb",
    "parse_threshold",
    "robustness",
    "uncertainty_box",
    "worst_decay_rate",
    "worst_max_re",
]

#: A margin below this relative error (10%) raises the ``fragile`` warning (settable).
FRAGILE_THRESHOLD = 0.1
#: How far each parameter margin is searched, in relative error (each direction).
PARAM_SEARCH = 0.5
#: The actuator-gain margin is searched on (0, 1] below and [1, GAIN_SEARCH_HI] above.
GAIN_SEARCH_HI = 10.0
#: Interior samples of a box by default (scrambled Sobol, fixed seed).
DEFAULT_SAMPLES = 1024
#: The most interior samples a box may ask for.
MAX_SAMPLES = 1_000_000
#: The seed of the scrambled Sobol sequence (same input, same output).
SOBOL_SEED = 20
#: Most box dimensions (its 2^d vertices are all evaluated).
MAX_BOX_DIMS = 14
_GRID = 41  # grid points per search side before bisection
_BISECT = 34  # bisection steps (2^-34 of a grid cell: 1e-12 of the search range)
_NEWTON_STEPS = 60

_NUMBER = re.compile(r"^\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?(?:/\d+)?)\s*(%?)\s*$")


# ---------------------------------------------------------------------------
# The uncertainty box
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ParamRange:
    """One perturbed parameter: ``lo..hi`` absolute, or relative (``-0.1..0.1`` for -10%:+10%).

    ``option`` is where it came from (``--perturb``, ``perturb=``), for messages found
    once the system is known.
    """

    name: str
    lo: float
    hi: float
    relative: bool
    text: str
    option: str = field(default="--perturb", compare=False, repr=False)

    def absolute(self, nominal: float) -> tuple[float, float]:
        """The range in the parameter's own units."""
        if not self.relative:
            return self.lo, self.hi
        return nominal * (1 + self.lo), nominal * (1 + self.hi)


@dataclass(frozen=True)
class ActuatorRange:
    """Actuator gain ``lo..hi`` of input ``index`` (0-based), or of every input (None).

    ``option`` is where it came from (``--actuator-gain``, ``actuator_gain=``): a message
    about the input, found only once the system is known, names it.
    """

    index: int | None
    lo: float
    hi: float
    text: str
    option: str = field(default="--actuator-gain", compare=False, repr=False)


@dataclass(frozen=True)
class Box:
    """The uncertainty box: perturbed parameters and actuator gains."""

    params: tuple[ParamRange, ...] = ()
    actuator: tuple[ActuatorRange, ...] = ()
    samples: int = DEFAULT_SAMPLES

    @property
    def empty(self) -> bool:
        """True when nothing is perturbed."""
        return not self.params and not self.actuator


def _number(text: str, option: str) -> tuple[float, bool]:
    m = _NUMBER.match(text)
    if m is None:
        raise UsageError(f"{option}: {text.strip()!r} is not a number (e.g. 3.3, 33/10 or +10%)")
    try:
        v = float(Fraction(m.group(1)))
    except (ValueError, ZeroDivisionError):
        raise UsageError(f"{option}: {text.strip()!r} is not a number") from None
    if not math.isfinite(v) or abs(v) > 1e12:
        raise UsageError(f"{option}: {text.strip()!r} is out of range (|value| <= 1e12)")
    pct = m.group(2) == "%"
    return (v / 100 if pct else v), pct


def _range(text: str, option: str) -> tuple[float, float, bool]:
    parts = text.split(":")
    if len(parts) > 2 or not text.strip():
        raise UsageError(f"{option}: expected LO:HI (e.g. -10%:+10% or 2.7:3.3) or one value, got {text!r}")
    vals = [_number(p, option) for p in parts]
    if len({pct for _, pct in vals}) > 1:
        raise UsageError(f"{option}: {text!r} mixes a relative (%) and an absolute end; give both ends alike")
    lo, hi = vals[0][0], vals[-1][0]
    if lo > hi:
        raise UsageError(f"{option}: {text!r}: the lower end is above the upper end")
    return lo, hi, vals[0][1]


def box_option(box: Box | None) -> str:
    """The option (or keyword) the box's parameters came from, for messages: ``--perturb`` by default."""
    return box.params[0].option if box is not None and box.params else "--perturb"


def uncertainty_box(
    perturb: Iterable[str],
    actuator: Iterable[str],
    samples: int,
    *,
    perturb_label: str = "perturb",
    actuator_label: str = "actuator_gain",
    samples_label: str = "samples=",
) -> Box | None:
    """The uncertainty box of perturbed-parameter and actuator-gain texts (None when nothing is perturbed).

    Parameters
    ----------
    perturb
        :func:`parse_perturb` texts, e.g. ``M_c=-10%:+10%``.
    actuator
        :func:`parse_actuator` texts, e.g. ``0.8:1.2`` or ``2=-20%:+20%``.
    samples
        Interior points of the box besides its vertices, 0 to :data:`MAX_SAMPLES`.
    perturb_label, actuator_label, samples_label
        Where each came from, for messages (the API's keywords by default; the CLI
        passes its options).

    Raises
    ------
    UsageError
        For a malformed text or a number of samples out of range.
    """
    if isinstance(samples, bool) or not isinstance(samples, int) or not 0 <= samples <= MAX_SAMPLES:
        if samples_label.startswith("--"):  # an option: typed as an integer already
            raise UsageError(f"{samples_label} {samples}: expected 0 to {MAX_SAMPLES}")
        raise UsageError(f"{samples_label}{samples!r}: expected an integer from 0 to {MAX_SAMPLES}")
    box = Box(
        tuple(parse_perturb(t, perturb_label) for t in perturb),
        tuple(parse_actuator(t, None, actuator_label) for t in actuator),
        samples,
    )
    return None if box.empty else box


def parse_perturb(text: str, option: str = "--perturb") -> ParamRange:
    """``NAME=-10%:+10%`` (relative), ``NAME=2.7:3.3`` (absolute) or ``NAME=+10%`` (one point).

    Raises
    ------
    UsageError
        Naming the option, for a malformed text (no expression is evaluated).
    """
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise UsageError(f"{option}: expected NAME=LO:HI (e.g. M_c=-10%:+10%), got {text!r}")
    lo, hi, rel = _range(rest, f"{option} {name}")
    if rel and lo <= -1:
        raise UsageError(f"{option} {name}: a relative error of -100% or less makes the parameter zero or negative")
    return ParamRange(name, lo, hi, rel, text.strip(), option)


def parse_threshold(text: str | float, option: str = "--fragile-threshold") -> float:
    """A relative threshold: ``10%`` or ``0.1`` (0 to 1)."""
    if isinstance(text, int | float) and not isinstance(text, bool):
        v = float(text)
    else:
        raw, pct = _number(str(text), option)
        v = raw
        del pct
    if not 0 <= v <= 1:
        raise UsageError(f"{option}: {text!r}: expected a relative error from 0 to 100%")
    return v


def parse_actuator(text: str, m: int | None = None, option: str = "--actuator-gain") -> ActuatorRange:
    """``LO:HI`` for every input, ``I=LO:HI`` for input I (1-based); relative ``-20%:+20%`` means 0.8:1.2."""
    head, sep, rest = text.partition("=")
    index: int | None = None
    if sep:
        if not head.strip().isdigit() or int(head) < 1:
            raise UsageError(f"{option}: expected I=LO:HI with I an input number from 1, got {text!r}")
        index = int(head) - 1
        if m is not None and index >= m:
            raise UsageError(f"{option}: input {index + 1} does not exist (the system has {m})")
    else:
        rest = text
    lo, hi, rel = _range(rest, option)
    if rel:
        lo, hi = 1 + lo, 1 + hi
    if lo < 0:
        raise UsageError(f"{option}: {text!r}: an actuator gain is not negative")
    return ActuatorRange(index, lo, hi, text.strip(), option)


# ---------------------------------------------------------------------------
# Compiled plant and law
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopModel:
    """The perturbable plant and the nominal law of one system, compiled for stacks.

    Attributes
    ----------
    n, m
        Coordinates and inputs.
    qd : numpy.ndarray, shape (n,)
    params : tuple of str
        The plant's parameters, in the order of the columns of ``theta``.
    physical : tuple of str
        Those that are physical (a number in the file, not derived): the margins' rows.
    nominal : numpy.ndarray, shape (k,)
        Their nominal values.
    gains : tuple of str
        The law's gain names (the columns of :attr:`Design.gains`).
    """

    n: int
    m: int
    qd: np.ndarray
    params: tuple[str, ...]
    physical: tuple[str, ...]
    nominal: np.ndarray
    gains: tuple[str, ...]
    _plant: Callable[..., list[Any]]
    _law: Callable[..., list[Any]]
    _plant_shapes: tuple[tuple[str, tuple[int, ...]], ...]
    _law_shapes: tuple[tuple[str, tuple[int, ...]], ...]
    _z_star: np.ndarray
    _which: tuple[int, ...]
    _md_inverse: bool

    def plant(self, q: np.ndarray, theta: np.ndarray) -> dict[str, np.ndarray]:
        """``M, gradV, hessV, G, dG`` (``dG[:, j] = dG/dq_j``) at rows of ``q`` (N, n), ``theta`` (N, k)."""
        return _unpack(self._plant(*q.T, *theta.T), self._plant_shapes, q.shape[0])

    def law(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """``a, Da, b, Db, e, f, Mn`` of the nominal law at rows of ``q`` (N, n) (module docstring)."""
        raw = _unpack(self._law(*q.T), self._law_shapes, q.shape[0])
        return _law_parts(raw, self._z_star, self._which, len(self.gains), self._md_inverse)


def _unpack(values: list[Any], shapes: tuple[tuple[str, tuple[int, ...]], ...], N: int) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    k = 0
    for name, shape in shapes:
        size = int(np.prod(shape)) if shape else 1
        cols = [np.broadcast_to(np.asarray(v, dtype=float), (N,)) for v in values[k : k + size]]
        k += size
        out[name] = (np.stack(cols, axis=-1) if cols else np.zeros((N, 0))).reshape((N, *shape))
    return out


def _compile(args: Sequence[sp.Symbol], blocks: Sequence[tuple[str, tuple[int, ...], list[sp.Expr]]]) -> tuple[Callable[..., list[Any]], tuple[tuple[str, tuple[int, ...]], ...]]:
    flat = [e for _, _, es in blocks for e in es]
    fn = numeric_function(list(args), flat, modules="numpy", cse=True)
    return fn, tuple((name, shape) for name, shape, _ in blocks)


def _plant_values(system: System, extra: Sequence[str]) -> tuple[dict[sp.Symbol, sp.Expr], set[str]]:
    """Parameter values with the physical parameters (and ``extra``) left as symbols.

    For a file, the system is rebuilt with those parameters ``null`` so that every
    derived parameter is an expression of them (re-derived in each sample).
    """
    from ..model.expr import free_names
    from ..model.system import build_system

    spec = system.spec
    if not spec.M:  # System.from_sympy: every parameter is its own value
        leaves = {str(s) for s in system.params}
        return {s: v for s, v in system.param_values.items() if str(s) not in leaves | set(extra)}, leaves
    leaves = set()
    for name, scalar, _ in spec.parameters:
        if name in system.overrides:
            continue  # --set gives it a value: a leaf only when it is a plain number
        if scalar.value is None:
            continue
        if scalar.is_number or not free_names(scalar.value):
            leaves.add(name)
    for name, text in system.overrides.items():
        if text.strip() and not free_names(text):
            leaves.add(name)
    nulls = {**dict(system.overrides), **{nm: "null" for nm in leaves | set(extra)}}
    built = build_system(spec, nulls)
    by_name = {str(s): s for s in built.params}
    vals = {by_name.get(str(s), s): v for s, v in built.param_values.items()}
    return vals, leaves


def compile_loop(system: System, *, perturb: Sequence[str] = (), option: str = "--perturb") -> LoopModel:
    """Compile the plant (its parameters free) and the nominal law of ``system`` for stacks.

    Parameters
    ----------
    system
        A numeric system (no free parameters).
    perturb
        Names given to ``--perturb``; a derived parameter named here is perturbed
        directly (its own inputs no longer enter it).
    option
        Where the names came from, for messages (``--perturb``, ``perturb=``).  The designs (gains, Kv, C)
        are not compiled in: they are the rows of :class:`Design`.

    Raises
    ------
    UsageError
        For an unknown parameter, or one that does not enter M, V or G.
    """
    names = {str(s) for s in system.params}
    for nm in perturb:
        if nm not in names:
            listed = ", ".join(sorted(names)) or "none"
            raise UsageError(f"{option} {nm}: unknown parameter '{nm}' (parameters: {listed})")
    pvals, leaves = _plant_values(system, perturb)
    q = list(system.q)
    n, m = system.n, system.m
    Mt = sp.Matrix(system.M).xreplace(pvals).xreplace(pvals)
    Vt = as_expr(system.V).xreplace(pvals).xreplace(pvals)
    Gt = sp.Matrix(system.G).xreplace(pvals).xreplace(pvals)
    free = sorted({s for e in [*Mt, Vt, *Gt] for s in e.free_symbols if s not in q}, key=str)
    for nm in perturb:
        if nm not in {str(s) for s in free}:
            raise UsageError(
                f"{option} {nm}: '{nm}' does not enter M, V or G (the plant); the law's parameters stay nominal"
            )
    theta = list(free)
    nominal = np.array([float(sp.N(_nominal(system, s), 30)) for s in theta])
    gradV = [sp.diff(Vt, x) for x in q]
    plant_blocks = [
        ("M", (n, n), list(Mt)),
        ("gradV", (n,), gradV),
        ("hessV", (n, n), [sp.diff(g, x) for g in gradV for x in q]),
        ("G", (n, m), list(Gt)),
        ("dG", (n, n, m), [e for x in q for e in Gt.diff(x)]),
    ]
    pf, pshapes = _compile([*q, *theta], plant_blocks)
    lf, lshapes, gains, which, md_inverse, z_star = _law_functions(system)
    # A relative error of a parameter that is 0 is no error: such a parameter has no margin.
    physical = tuple(str(s) for s, v in zip(theta, nominal, strict=True) if str(s) in leaves and v != 0)
    return LoopModel(
        n, m, np.array(system.qd_floats()), tuple(str(s) for s in theta), physical, nominal, gains,
        pf, lf, pshapes, lshapes, z_star, which, md_inverse,
    )  # fmt: skip


def _nominal(system: System, s: sp.Symbol) -> sp.Expr:
    for k, v in system.param_values.items():
        if str(k) == str(s):
            return v
    raise UsageError(f"parameter {s} has no value")


def _law_functions(system: System) -> tuple[
    Callable[..., list[Any]], tuple[tuple[str, tuple[int, ...]], ...], tuple[str, ...], tuple[int, ...], bool, np.ndarray
]:
    """The law's blocks (:func:`idapbc_cli.analysis.law.law_terms`) and their second derivatives, compiled.

    Only derivatives of the file's own expressions are formed symbolically (no
    inverse): ``Mq, dM, Mdx, dMdx, gradV, hessV, G, dG, z, gz, Hz, J20``; the
    products and inverses of the law are taken numerically (:func:`_law_parts`).
    """
    from .law import law_terms

    t = law_terms(system)
    q = list(system.q)
    n, m = system.n, system.m
    blocks: list[tuple[str, tuple[int, ...], list[sp.Expr]]] = [
        (b.name, b.shape, list(b.entries)) for b in t.q_blocks
    ]
    gradV = [sp.diff(t.V, x) for x in q]
    blocks.append(("hessV", (n, n), [sp.diff(g, x) for g in gradV for x in q]))
    blocks.append(("dG", (n, n, m), [e for x in q for e in t.G.diff(x)]))
    gz = [[sp.diff(z, x) for x in q] for z in t.zs]
    blocks.append(("Hz", (len(t.zs), n, n), [sp.diff(g, x) for row in gz for g in row for x in q]))
    J20 = t.J2.xreplace({pp: 0 for pp in system.p}) if t.J2 is not None else sp.zeros(n, n)
    blocks.append(("J20", (n, n), list(J20)))
    fn, shapes = _compile(q, blocks)
    gains = system.gain_names
    which = tuple(gains.index(inv.gain) for inv in system.invariants)
    return fn, shapes, gains, which, t.md_inverse, np.array(t.z_star_floats)


def _law_parts(
    raw: dict[str, np.ndarray], z_star: np.ndarray, which: tuple[int, ...], ngains: int, md_inverse: bool
) -> dict[str, np.ndarray]:
    """``a, Da, b, Db, e, f, Mn`` (module docstring) from the compiled blocks, by the chain rule.

    ``d(X^-1) = -X^-1 dX X^-1``; ``G^+ = (G^T G)^-1 G^T``; ``grad V_dh`` per gain is
    ``sum_i (z_i - z_i*) grad z_i`` with derivative ``sum_i grad z_i grad z_i^T + (z_i - z_i*) Hess z_i``.
    """
    M = raw["Mq"]
    Minv = _inv_rows(M)
    dMinv = -np.einsum("rab,rjbc,rcd->rjad", Minv, raw["dM"], Minv)  # [:, j] = d(M^-1)/dq_j
    X = raw["Mdx"]
    if md_inverse:
        Md_inv, dMd_inv = X, raw["dMdx"]
        Md = _inv_rows(X)
        dMd = -np.einsum("rab,rjbc,rcd->rjad", Md, dMd_inv, Md)
    else:
        Md, dMd = X, raw["dMdx"]
        Md_inv = _inv_rows(X)
    G, dG = raw["G"], raw["dG"]
    GT = np.swapaxes(G, 1, 2)
    N = _inv_rows(GT @ G)
    Gp = N @ GT  # (R, m, n)
    dGT = np.swapaxes(dG, 2, 3)  # [:, j] = dG^T/dq_j
    dGp = -np.einsum("rab,rjbc,rcd->rjad", N, dGT @ G[:, None] + GT[:, None] @ dG, Gp) + np.einsum("rab,rjbc->rjac", N, dGT)
    gV, hV = raw["gradV"], raw["hessV"]
    a = np.einsum("rij,rj->ri", Gp, gV)
    Da = np.einsum("rjab,rb->raj", dGp, gV) + Gp @ hV
    R, n = gV.shape
    z, gz, Hz = raw["z"], raw["gz"], raw["Hz"]
    dz = z - z_star[None, :]
    v = np.zeros((R, ngains, n))
    dv = np.zeros((R, ngains, n, n))
    for i, g in enumerate(which):
        v[:, g] += dz[:, i, None] * gz[:, i]
        dv[:, g] += gz[:, i, :, None] * gz[:, i, None, :] + dz[:, i, None, None] * Hz[:, i]
    W = Gp @ Md @ Minv  # (R, m, n)
    dW = (
        np.einsum("rjab,rbc->rjac", dGp, Md @ Minv)
        + np.einsum("rab,rjbc,rcd->rjad", Gp, dMd, Minv)
        + np.einsum("rab,rjbc->rjac", Gp @ Md, dMinv)
    )
    b = np.einsum("rij,rgj->rgi", W, v)
    Db = np.einsum("rjab,rgb->rgaj", dW, v) + np.einsum("rab,rgbj->rgaj", W, dv)
    e = Gp @ raw["J20"] @ Md_inv
    f = GT @ Md_inv
    return {"a": a, "Da": Da, "b": b, "Db": Db, "e": e, "f": f, "Mn": M}


# ---------------------------------------------------------------------------
# Linearizations on stacks
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Design:
    """A population of ``D`` designs of one law: gains (D, g), Kv (D, m, m), C (D, m, n)."""

    gains: np.ndarray
    Kv: np.ndarray
    C: np.ndarray

    @classmethod
    def one(cls, model: LoopModel, gains: Mapping[str, float], Kv: Any, C: Any = None) -> Design:
        """One design from gain values, Kv (m x m) and C (m x n or None)."""
        k = np.array([[float(gains[g]) for g in model.gains]])
        Kv_a = np.asarray(Kv, dtype=float).reshape(1, model.m, model.m)
        C_a = np.zeros((1, model.m, model.n)) if C is None else np.asarray(C, dtype=float).reshape(1, model.m, model.n)
        return cls(k, Kv_a, C_a)

    @property
    def size(self) -> int:
        """D."""
        return int(self.gains.shape[0])


@dataclass(frozen=True)
class LoopStack:
    """The D x S linearizations of :func:`closed_loops`.

    Attributes
    ----------
    A : numpy.ndarray, shape (D, S, 2n, 2n)
        In ``(q, qdot)``; NaN where no equilibrium was found.
    q_star : numpy.ndarray, shape (D, S, n)
    found : numpy.ndarray of bool, shape (D, S)
        Newton from q_d converged to an equilibrium.
    max_re : numpy.ndarray, shape (D, S)
        Largest real part (``+inf`` where no equilibrium was found).
    hurwitz : numpy.ndarray of bool, shape (D, S)
        ``max_re`` below minus the float band ``sqrt(eps) max(1, |A|_F)`` (never hurwitz inside it).
    eigenvalues : numpy.ndarray of complex, shape (D, S, 2n)
        NaN where no equilibrium was found.
    """

    A: np.ndarray
    q_star: np.ndarray
    found: np.ndarray
    max_re: np.ndarray
    hurwitz: np.ndarray
    eigenvalues: np.ndarray


def _u0(law: dict[str, np.ndarray], k: np.ndarray, C: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u0 = law["a"] - np.einsum("rg,rgi->ri", k, law["b"]) - np.einsum("rij,rj->ri", C, dq)
    Du0 = law["Da"] - np.einsum("rg,rgij->rij", k, law["Db"]) - C
    return u0, Du0


def _stiffness(pl: dict[str, np.ndarray], lam: np.ndarray, u0: np.ndarray, Du0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = lam * u0  # Lambda u0
    F = pl["gradV"] - np.einsum("rij,rj->ri", pl["G"], w)
    GL = pl["G"] * lam[:, None, :]
    K = pl["hessV"] - np.einsum("rjim,rm->rij", pl["dG"], w) - GL @ Du0
    return F, K


def closed_loops(model: LoopModel, design: Design, theta: np.ndarray, lam: np.ndarray) -> LoopStack:
    """Linearize the perturbed plant under each design at each sample (module docstring).

    Parameters
    ----------
    model
        From :func:`compile_loop`.
    design
        ``D`` designs.
    theta : numpy.ndarray, shape (S, k)
        The plant's parameter values (columns in ``model.params``).
    lam : numpy.ndarray, shape (S, m)
        Actuator gains per input.

    Returns
    -------
    LoopStack
        Rows ``(d, s)``.  The equilibrium is Newton's from q_d (vectorized, at most
        60 steps); where it does not converge (or leaves the region where the model
        evaluates), ``found`` is False and the sample counts as not hurwitz.
    """
    D, S, n = design.size, theta.shape[0], model.n
    R = D * S
    th = np.tile(theta, (D, 1))
    la = np.tile(lam, (D, 1))
    k = np.repeat(design.gains, S, axis=0)
    Kv = np.repeat(design.Kv, S, axis=0)
    C = np.repeat(design.C, S, axis=0)
    qd = np.broadcast_to(model.qd, (R, n))
    q = qd.copy()
    active = np.ones(R, dtype=bool)
    found = np.zeros(R, dtype=bool)
    first: tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray] | None = None
    moved = False
    with np.errstate(all="ignore"):
        for _ in range(_NEWTON_STEPS):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            qi = q[idx]
            pl = model.plant(qi, th[idx])
            lw = model.law(qi)
            u0, Du0 = _u0(lw, k[idx], C[idx], qi - qd[idx])
            F, K = _stiffness(pl, la[idx], u0, Du0)
            if first is None:
                first = (pl, lw, K)
            scale = 1.0 + np.max(np.abs(pl["gradV"]), axis=1) + np.max(np.abs(np.einsum("rij,rj->ri", pl["G"], la[idx] * u0)), axis=1)
            small = np.max(np.abs(F), axis=1) <= 1e-13 * scale
            ok = np.isfinite(F).all(axis=1) & np.isfinite(K).all(axis=(1, 2))
            found[idx[small & ok]] = True
            active[idx[small | ~ok]] = False
            go = ~small & ok
            if not go.any():
                continue
            moved = True
            gi = idx[go]
            try:
                step = np.linalg.solve(K[go], F[go][..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = np.stack([_lstsq(Kr, Fr) for Kr, Fr in zip(K[go], F[go], strict=True)])
            q[gi] = q[gi] - step
            far = ~np.isfinite(q[gi]).all(axis=1) | (np.max(np.abs(q[gi] - qd[gi]), axis=1) > 1e3)
            active[gi[far]] = False
        if moved or first is None:
            pl = model.plant(q, th)
            lw = model.law(q)
            u0, Du0 = _u0(lw, k, C, q - qd)
            _, K = _stiffness(pl, la, u0, Du0)
        else:  # no row left q_d: the first evaluation is the one at the equilibrium
            pl, lw, K = first
        Minv = _inv_rows(np.where(found[:, None, None], pl["M"], np.eye(n)))
        up = lw["e"] - Kv @ lw["f"]
        B = (pl["G"] * la[:, None, :]) @ up @ lw["Mn"]
        A = np.zeros((R, 2 * n, 2 * n))
        A[:, :n, n:] = np.eye(n)
        A[:, n:, :n] = -Minv @ K
        A[:, n:, n:] = Minv @ B
        good = found & np.isfinite(A).all(axis=(1, 2))
        A[~good] = np.nan
        mre = np.full(R, np.inf)
        eig = np.full((R, 2 * n), np.nan + 0j)
        if good.any():
            ev = np.linalg.eigvals(A[good])
            eig[good] = ev
            mre[good] = np.max(ev.real, axis=1)
        band = AMBIGUOUS_RTOL * np.maximum(1.0, np.linalg.norm(np.nan_to_num(A).reshape(R, -1), axis=1))
        hurwitz = good & (mre < -band)
    return LoopStack(
        A.reshape(D, S, 2 * n, 2 * n), q.reshape(D, S, n), good.reshape(D, S), mre.reshape(D, S),
        hurwitz.reshape(D, S), eig.reshape(D, S, 2 * n),
    )  # fmt: skip


def _lstsq(K: np.ndarray, F: np.ndarray) -> np.ndarray:
    try:
        return np.asarray(np.linalg.lstsq(K, F, rcond=None)[0])
    except (np.linalg.LinAlgError, ValueError):
        return np.full_like(F, np.nan)


def _inv_rows(X: np.ndarray) -> np.ndarray:
    """Inverses of a stack; a singular or non-finite row gives NaN (that sample is then not hurwitz)."""
    bad = ~np.isfinite(X).all(axis=(1, 2))
    Y = np.where(bad[:, None, None], np.eye(X.shape[-1]), X)
    try:
        return np.where(bad[:, None, None], np.nan, np.linalg.inv(Y))
    except np.linalg.LinAlgError:
        out = np.full_like(Y, np.nan)
        for r in np.flatnonzero(~bad):
            try:
                out[r] = np.linalg.inv(Y[r])
            except np.linalg.LinAlgError:
                pass
        return out


def worst_max_re(model: LoopModel, design: Design, theta: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The worst (largest) max Re over the samples, per design, and the sample where it occurs.

    This is the robust figure a tuner maximizes ``-worst`` of: ``(D,)`` worst max Re
    (``+inf`` where some sample has no equilibrium) and ``(D,)`` sample indices.
    """
    st = closed_loops(model, design, theta, lam)
    idx = np.argmax(st.max_re, axis=1)
    return st.max_re[np.arange(design.size), idx], idx


def worst_decay_rate(
    model: LoopModel, design: Design, theta: np.ndarray, lam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The worst decay rate over the samples per design, by the one rule of :mod:`idapbc_cli.analysis.figures`.

    ``sigma = -max Re`` of each sample's spectrum
    (:func:`idapbc_cli.analysis.figures.spectral_figures`), ``-inf`` where a sample has
    no equilibrium; the worst is the smallest over the samples.

    Returns
    -------
    worst_sigma : numpy.ndarray, shape (D,)
    at : numpy.ndarray of int, shape (D,)
        The sample index of the worst.
    nominal_free : numpy.ndarray of bool, shape (D,)
        Every sample of the design had an equilibrium.
    """
    from .figures import spectral_figures

    st = closed_loops(model, design, theta, lam)
    D, S, k = st.eigenvalues.shape
    sigma = np.full(D * S, -np.inf)
    good = st.found.reshape(-1)
    if good.any():
        sigma[good] = spectral_figures(st.eigenvalues.reshape(-1, k)[good]).sigma
    sigma = sigma.reshape(D, S)
    at = np.argmin(sigma, axis=1)
    return sigma[np.arange(D), at], at, np.asarray(st.found.all(axis=1))


# ---------------------------------------------------------------------------
# The box: vertices and a scrambled Sobol interior
# ---------------------------------------------------------------------------


def _dims(model: LoopModel, box: Box) -> list[tuple[str, int, float, float]]:
    """Box dimensions: (kind, column, lo, hi); kind 'p' a parameter column, 'a' an input (-1: all)."""
    dims: list[tuple[str, int, float, float]] = []
    seen: set[str] = set()
    for r in box.params:
        if r.name in seen:
            raise UsageError(f"{r.option} {r.name}: given twice")
        seen.add(r.name)
        j = model.params.index(r.name)
        if r.relative and model.nominal[j] == 0:
            raise UsageError(f"{r.option} {r.name}: the parameter is 0, so a relative error does not move it; give LO:HI")
        lo, hi = r.absolute(float(model.nominal[j]))
        dims.append(("p", j, min(lo, hi), max(lo, hi)))
    inputs: set[int] = set()
    for a in box.actuator:
        if a.index is None and (inputs or any(d[0] == "a" for d in dims)) or (a.index is not None and (a.index in inputs or any(d[0] == "a" and d[1] == -1 for d in dims))):
            raise UsageError(f"{a.option}: an input is given twice (one range for all inputs, or one per input)")
        if a.index is not None:
            inputs.add(a.index)
        dims.append(("a", -1 if a.index is None else a.index, a.lo, a.hi))
    if len(dims) > MAX_BOX_DIMS:
        raise UsageError(f"the box has {len(dims)} dimensions; the limit is {MAX_BOX_DIMS} (2^d vertices are evaluated)")
    return dims


def box_points(model: LoopModel, box: Box) -> tuple[np.ndarray, np.ndarray, int]:
    """The sampled points of the box: every vertex, then ``box.samples`` scrambled Sobol points.

    A range of zero width (``NAME=+10%``) is a fixed value, not a dimension; a box
    with no dimension left is its one point.

    Returns
    -------
    theta : numpy.ndarray, shape (S, k)
    lam : numpy.ndarray, shape (S, m)
    vertices : int
        How many of the first rows are vertices.
    """
    import warnings

    from scipy.stats import qmc

    dims = _dims(model, box)
    free = [d for d in dims if d[3] > d[2]]
    d = len(free)
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=d))) if d else np.zeros((1, 0))
    if d and box.samples > 0:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # balance needs a power of 2; any count is valid
            sob = qmc.Sobol(d, scramble=True, seed=SOBOL_SEED).random(box.samples)
        unit = np.vstack([corners, sob])
    else:
        unit = corners
    S = unit.shape[0]
    theta = np.tile(model.nominal, (S, 1))
    lam = np.ones((S, model.m))
    c = 0
    for kind, j, lo, hi in dims:
        if hi > lo:
            v = lo + (hi - lo) * unit[:, c]
            c += 1
        else:
            v = np.full(S, lo)
        if kind == "p":
            theta[:, j] = v
        elif j == -1:
            lam[:] = v[:, None]
        else:
            lam[:, j] = v
    return theta, lam, corners.shape[0]


@dataclass(frozen=True)
class BoxResult:
    """The robust verdict over a sampled box.

    Attributes
    ----------
    passed : bool
        Every sampled point is hurwitz (sampling is not a proof).
    points, vertices
        How many points were evaluated, and how many of them are vertices.
    hurwitz_points : int
    worst_max_re : float
        The largest real part over the points (``inf``: some point has no equilibrium near q_d).
    worst_at : dict
        Parameter and actuator values of the worst point.
    no_equilibrium : int
        Points where Newton from q_d found no equilibrium.
    max_offset : float
        The largest ``|q* - q_d|`` over the points with an equilibrium.
    offset_at : dict
        Where it occurs.
    box : tuple of str
        The ranges as given.
    """

    passed: bool
    points: int
    vertices: int
    hurwitz_points: int
    worst_max_re: float
    worst_at: dict[str, float]
    no_equilibrium: int
    max_offset: float
    offset_at: dict[str, float]
    box: tuple[str, ...]

    def __repr__(self) -> str:
        return short_repr("BoxResult", [
            ("passed", self.passed), ("points", self.points), ("hurwitz_points", self.hurwitz_points),
            ("worst_max_re", self.worst_max_re), ("worst_at", self.worst_at),
        ])

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "verdict": "pass" if self.passed else "fail",
            "points": self.points,
            "vertices": self.vertices,
            "sobol_seed": SOBOL_SEED,
            "hurwitz_points": self.hurwitz_points,
            "worst_max_re": _finite(self.worst_max_re),
            "worst_at": dict(self.worst_at),
            "no_equilibrium": self.no_equilibrium,
            "max_offset": self.max_offset,
            "offset_at": dict(self.offset_at),
            "box": list(self.box),
        }


def _sig(x: float | None) -> float | None:
    """A margin to 9 significant digits (the bisection's crossing is good to about 1e-11)."""
    return None if x is None else float(f"{x:.9g}")


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _where(model: LoopModel, box: Box, theta: np.ndarray, lam: np.ndarray) -> dict[str, float]:
    out: dict[str, float] = {}
    for r in box.params:
        out[r.name] = float(theta[model.params.index(r.name)])
    for a in box.actuator:
        key = "actuator" if a.index is None else f"actuator[{a.index + 1}]"
        out[key] = float(lam[0 if a.index is None else a.index])
    return out


def evaluate_box(model: LoopModel, design: Design, box: Box) -> BoxResult:
    """Every vertex and the Sobol interior of ``box``, for one design."""
    theta, lam, nv = box_points(model, box)
    st = closed_loops(model, design, theta, lam)
    mre, hur, found = st.max_re[0], st.hurwitz[0], st.found[0]
    w = int(np.argmax(mre))
    off = np.where(found, np.linalg.norm(st.q_star[0] - model.qd, axis=1), -1.0)
    o = int(np.argmax(off))
    return BoxResult(
        passed=bool(hur.all()), points=int(mre.size), vertices=nv, hurwitz_points=int(hur.sum()),
        worst_max_re=float(mre[w]), worst_at=_where(model, box, theta[w], lam[w]),
        no_equilibrium=int((~found).sum()), max_offset=float(max(off[o], 0.0)),
        offset_at=_where(model, box, theta[o], lam[o]),
        box=box_texts(box),
    )  # fmt: skip


# ---------------------------------------------------------------------------
# Margins without a box
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ParamMargin:
    """The relative errors of one parameter that first destabilize: below (<= 0) and above (>= 0).

    ``None`` on a side: hurwitz over the whole search (``PARAM_SEARCH``, 50%).
    """

    name: str
    nominal: float
    down: float | None
    up: float | None

    @property
    def smallest(self) -> float | None:
        """The smaller of ``|down|`` and ``up`` (None: stable over the whole search)."""
        sides = [abs(x) for x in (self.down, self.up) if x is not None]
        return min(sides) if sides else None

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"name": self.name, "nominal": self.nominal, "down": _sig(self.down), "up": _sig(self.up)}


@dataclass(frozen=True)
class Margins:
    """Actuator-gain interval and per-parameter margins of a hurwitz linearization.

    Attributes
    ----------
    gain_lo, gain_hi
        The common actuator gain (all inputs scaled alike) stays hurwitz on
        ``(gain_lo, gain_hi)``; ``gain_lo`` 0 when it holds down to 0, ``gain_hi``
        None when it holds up to ``GAIN_SEARCH_HI`` (10).
    params
        One row per physical parameter of M, V and G.
    threshold
        The ``fragile`` threshold the margins were judged against.
    """

    gain_lo: float
    gain_hi: float | None
    params: tuple[ParamMargin, ...]
    threshold: float

    def __repr__(self) -> str:
        low = self.smallest_param
        return short_repr("Margins", [
            ("gain", (self.gain_lo, self.gain_hi)),
            ("smallest", None if low is None else f"{low.name} {low.smallest:.3g}"),
            ("params", len(self.params)), ("threshold", self.threshold),
        ])

    @property
    def gain_margin(self) -> float:
        """The smallest relative actuator error that destabilizes: ``min(1 - lo, hi - 1)``."""
        return min(1.0 - self.gain_lo, (self.gain_hi - 1.0) if self.gain_hi is not None else math.inf)

    @property
    def smallest_param(self) -> ParamMargin | None:
        """The parameter with the smallest margin (None when none destabilizes within 50%)."""
        rows = [p for p in self.params if p.smallest is not None]
        return min(rows, key=lambda p: (p.smallest, self.params.index(p))) if rows else None

    @property
    def fragile(self) -> list[str]:
        """What falls below the threshold, in words (empty: not fragile)."""
        out = []
        if self.gain_margin < self.threshold:
            hi = "" if self.gain_hi is None else f" and {self.gain_hi:.4g}"
            out.append(f"actuator gain {self.gain_lo:.4g}{hi}")
        for p in self.params:
            s = p.smallest
            if s is not None and s < self.threshold:
                side = p.down if p.down is not None and abs(p.down) == s else p.up
                out.append(f"{p.name} {side:+.2%}")
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        sp_ = self.smallest_param
        return {
            "actuator_gain": {"lo": _sig(self.gain_lo), "hi": _sig(self.gain_hi), "search_hi": GAIN_SEARCH_HI},
            "actuator_margin": _sig(_finite(self.gain_margin)),
            "params": [p.as_dict() for p in self.params],
            "param_search": PARAM_SEARCH,
            "smallest_param": None if sp_ is None else {"name": sp_.name, "margin": _sig(sp_.smallest)},
            "threshold": self.threshold,
            "fragile": bool(self.fragile),
        }


def _first_unstable(
    model: LoopModel, design: Design, make: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    ends: np.ndarray, rows: int,
) -> list[float | None]:
    """For each row r, the first t in (0, ends[r]] (from 0) where the loop is not hurwitz, or None.

    ``make(t)`` with t of shape (rows, P) gives the points (theta, lam) of shape
    (rows * P, .).  A grid of 41 points, then 34 bisection steps between the last
    hurwitz and the first other grid point (deterministic).
    """
    fr = np.linspace(0.0, 1.0, _GRID)[1:]
    t = ends[:, None] * fr[None, :]
    th, la = make(t)
    hur = _below_zero(closed_loops(model, design, th, la)).reshape(rows, -1)
    out: list[float | None] = [None] * rows
    lo = np.zeros(rows)
    hi = np.zeros(rows)
    todo = np.zeros(rows, dtype=bool)
    for r in range(rows):
        bad = np.flatnonzero(~hur[r])
        if bad.size:
            i = int(bad[0])
            lo[r] = 0.0 if i == 0 else t[r, i - 1]
            hi[r] = t[r, i]
            todo[r] = True
    if not todo.any():
        return out
    for _ in range(_BISECT):
        mid = (lo + hi) / 2
        th, la = make(mid[:, None])
        h = _below_zero(closed_loops(model, design, th, la))
        lo = np.where(todo & h, mid, lo)
        hi = np.where(todo & ~h, mid, hi)
    for r in range(rows):
        if todo[r]:
            out[r] = float(hi[r])
    return out


def _below_zero(st: LoopStack) -> np.ndarray:
    """Largest real part below zero with an equilibrium (the margins locate the crossing itself)."""
    return np.asarray(st.found[0] & (st.max_re[0] < 0))


def margins(model: LoopModel, design: Design, threshold: float = FRAGILE_THRESHOLD) -> Margins:
    """Actuator-gain interval and per-parameter margins of one design (deterministic).

    Each side is a grid search from the nominal point outward, then bisection
    between the last point with max Re < 0 and the first without: the margin is
    where the loop *first* stops being hurwitz going outward (a loop that recovers
    further out is not counted as robust beyond that point).  All sides are
    searched in one stack: rows ``2j, 2j + 1`` are parameter ``j`` down and up,
    the last two rows the common actuator gain down (to 0) and up (to 10).
    """
    k = len(model.physical)
    cols = [model.params.index(p) for p in model.physical]
    nom = model.nominal
    nrows = 2 * k + 2

    def points(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P = t.shape[1]
        th = np.tile(nom, (nrows, P, 1))
        lam = np.ones((nrows, P))
        for i, j in enumerate(cols):
            th[2 * i, :, j] = nom[j] * (1 - t[2 * i])
            th[2 * i + 1, :, j] = nom[j] * (1 + t[2 * i + 1])
        lam[-2] = 1.0 - t[-2]
        lam[-1] = 1.0 + t[-1]
        return th.reshape(nrows * P, -1), np.repeat(lam.reshape(-1, 1), model.m, axis=1)

    ends = np.array([PARAM_SEARCH] * (2 * k) + [1.0, GAIN_SEARCH_HI - 1.0])
    found = _first_unstable(model, design, points, ends, nrows)
    rows = tuple(
        ParamMargin(
            p, float(nom[cols[i]]), None if (d := found[2 * i]) is None else -d, found[2 * i + 1]
        )
        for i, p in enumerate(model.physical)
    )
    down, up = found[-2], found[-1]
    return Margins(
        gain_lo=0.0 if down is None else 1.0 - down,
        gain_hi=None if up is None else 1.0 + up,
        params=rows,
        threshold=threshold,
    )


# ---------------------------------------------------------------------------
# What check reports
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Robustness:
    """Margins (always, on a hurwitz nominal linearization) and the box verdict (with a box).

    ``margins`` is None when the nominal linearization is not hurwitz (no margin to
    measure); ``box`` None without ``--perturb`` / ``--actuator-gain``.
    """

    margins: Margins | None
    box: BoxResult | None
    nominal_max_re: float
    note: str | None = None
    #: The box as given, when one was asked for (also when it could not be evaluated).
    requested: tuple[str, ...] = ()

    def __repr__(self) -> str:
        return short_repr("Robustness", [
            ("nominal_max_re", self.nominal_max_re), ("margins", self.margins is not None),
            ("box", None if self.box is None else ("pass" if self.box.passed else "fail")), ("note", self.note),
        ])

    def as_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {
            "nominal_max_re": _finite(self.nominal_max_re),
            "margins": None if self.margins is None else self.margins.as_dict(),
            "box": None if self.box is None else self.box.as_dict(),
            "note": self.note,
            "requested": list(self.requested),
        }


def robustness(
    system: System,
    gains: Mapping[str, float],
    Kv: Any,
    C: Any = None,
    box: Box | None = None,
    *,
    threshold: float = FRAGILE_THRESHOLD,
    with_margins: bool = True,
    nominal_hurwitz: bool | None = None,
    nominal_max_re: float | None = None,
) -> Robustness:
    """Margins and (with ``box``) the sampled robust verdict of one design of ``system``.

    Parameters
    ----------
    system
        Numeric system.
    gains, Kv, C
        The design judged (the probe or given gains; C None for the paper's law).
    box
        The uncertainty box (None or empty: margins only).
    threshold
        The ``fragile`` threshold (relative).
    with_margins
        Measure the margins (when the nominal linearization is hurwitz).
    nominal_hurwitz, nominal_max_re
        check's own verdict and largest real part of A_cl at the design (decided at
        50 digits or exactly).  Margins are measured only on a hurwitz one; when this
        module's linearization of the nominal plant does not reproduce it (it should:
        the same loop in other coordinates), the margins are left out with a note.
    """
    from ..base.deadline import step

    bx = box if box is not None and not box.empty else None
    if bx is None and nominal_hurwitz is False:
        return Robustness(None, None, float("nan") if nominal_max_re is None else nominal_max_re, _NOT_HURWITZ)
    requested = box_texts(bx) if bx is not None else ()
    model = compile_loop(system, perturb=[r.name for r in bx.params] if bx else (), option=box_option(bx))
    step("robustness")
    if bx is not None:
        for a in bx.actuator:
            if a.index is not None and a.index >= model.m:
                raise UsageError(f"{a.option}: input {a.index + 1} does not exist (the system has {model.m})")
    design = Design.one(model, gains, Kv, C)
    nominal = closed_loops(model, design, model.nominal[None, :], np.ones((1, model.m)))
    mre = float(nominal.max_re[0, 0])
    hurwitz = bool(nominal.hurwitz[0, 0]) if nominal_hurwitz is None else nominal_hurwitz
    note = None
    if nominal_max_re is not None and math.isfinite(mre):
        scale = float(np.linalg.norm(nominal.A[0, 0]))
        if abs(mre - nominal_max_re) > 1e-7 * max(1.0, scale):
            hurwitz, note = False, (
                f"the plant-versus-law linearization of the nominal plant (max Re {mre:.6g}) does not"
                f" reproduce A_cl's ({nominal_max_re:.6g}): margins left out"
            )
    mg = margins(model, design, threshold) if with_margins and hurwitz else None
    if mg is None and with_margins and note is None:
        note = _NOT_HURWITZ
    res = evaluate_box(model, design, bx) if bx is not None else None
    return Robustness(mg, res, mre if nominal_max_re is None else nominal_max_re, note, requested)


def box_texts(box: Box) -> tuple[str, ...]:
    """The ranges of a box as the user gave them."""
    return tuple(r.text for r in box.params) + tuple(a.text for a in box.actuator)


_NOT_HURWITZ = "the nominal linearization is not hurwitz: no margin to measure"
