"""The law's domain: the box around q_d in which the control law (3) is defined.

This module owns where the law stops being defined (docs/method.md, "The law's domain").
The law evaluates the blocks of :func:`idapbc_cli.analysis.law.law_terms` (``M``,
``M_d`` or ``M_d^-1``, the invariants ``z``, their derivatives, ``grad V``, ``G``,
``J2``) and solves with ``M``, ``M_d`` (or ``M_d^-1``) and ``G^T G``.  It is undefined
where one of them is:

* **sites** read off the sympy trees (never from text): a zero denominator (a negative
  power), a ``log`` argument ``<= 0``, the base of a fractional power (``sqrt``) ``< 0``,
  a pole of ``sec``/``tan`` (``cos = 0``) or ``csc``/``cot`` (``sin = 0``), an argument
  of ``asin``/``acos``/``atanh``/``acosh`` out of range; and ``det M = 0``,
  ``det M_d = 0``, ``det G^T G = 0``;
* numerically: a block that is not finite, ``M`` or ``M_d`` that is not positive
  definite (``M_d > 0`` is what makes ``H_d`` an energy function: its loss is an edge of
  the law's *validity*, reported with its own kind).

Each is scanned along every coordinate axis from ``q_d`` (the other coordinates at
``q_d``, momenta 0) in both directions up to :data:`SCAN_RANGE`, on a fixed grid of
:data:`SCAN_POINTS` points, and the first violation is refined by a 32-ary search.  An edge is
then named exactly where a closed form (a rational multiple of pi, ``acos``/``atan`` of a
rational, a rational or the square root of one) makes the site's expression vanish to
:data:`VERIFY_DIGITS` digits.  The box of the axis bounds is then sampled (corners, faces
and interior, :data:`BOX_SAMPLES` points): an off-axis violation shrinks the box about
``q_d`` (:class:`BoxStatus`).  Everything is deterministic: fixed grids, no randomness,
no clock.  The box is a sampled statement: off-axis singularities between the samples
are not excluded.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from fractions import Fraction

import numpy as np
import sympy as sp

from ..base.deadline import step
from ..base.reprs import short_repr
from ..model.expr import numeric_function
from ..model.system import System, with_annihilator
from .law import LawTerms, law_terms

__all__ = [
    "BOX_SAMPLES",
    "SCAN_POINTS",
    "SCAN_RANGE",
    "AxisDomain",
    "Bound",
    "BoxStatus",
    "Kind",
    "LawDomain",
    "Reason",
    "law_domain",
]

FloatArray = np.ndarray

#: Each axis is scanned over ``q_d,j +- SCAN_RANGE`` (a full turn; in the units of the coordinate).
SCAN_RANGE = 2 * math.pi
#: Grid points of the scan in each direction (a step of SCAN_RANGE / SCAN_POINTS, 1.5e-3).
SCAN_POINTS = 4096
#: Steps refining an edge, at most (each shrinks the bracket SPLIT-fold; the last far below a double's resolution), and of the golden-section search (twice as many).
BISECTIONS = 64
#: Points per bracket and step of the edge search (see :func:`_edges`).
SPLIT = 32
#: Points of the box's sample (corners, faces and interior), about this many.
BOX_SAMPLES = 4096
#: Rounds of shrinking the box about q_d after an off-axis violation.
SHRINK_ROUNDS = 8
#: An exact edge must make its site's expression vanish to this many digits.
VERIFY_DIGITS = 40
#: A closed form is tried when it is this close to the numeric edge (relative); it must then verify.
MATCH = 1e-6
#: Up to this n, positive definiteness of M and M_d is decided by their leading principal minors
#: (sites, exact); beyond it numerically by the smallest eigenvalue.
MAX_MINOR_N = 3
#: Sites whose expression has more operations than this are scanned but not named exactly.
MAX_EXACT_OPS = 400
#: A nonzero-only site whose margin's minimum along an axis is below this (relative to its size on
#: the scan) touches 0 there: an edge, though it does not change sign.
TOUCH_ZERO = 1e-12
#: Bounds closer than this (relative to max(1, |t|)) are one edge with several reasons.
SAME_EDGE = 1e-9
#: A numeric edge (a term not finite, an eigenvalue of M or M_d at 0) this close before a site's
#: edge (relative to max(1, |t|)) is that edge: near a degenerate edge the numeric tests round first.
NUMERIC_MERGE = 1e-4


class Kind(Enum):
    """What makes the law undefined (or its energy function invalid) at an edge."""

    DENOMINATOR = "zero denominator"
    LOG = "log argument <= 0"
    ROOT = "negative base of a fractional power"
    TRIG_POLE = "trigonometric pole"
    INVERSE_TRIG = "argument out of range"
    M_SINGULAR = "M singular"
    MD_SINGULAR = "M_d singular"
    GTG_SINGULAR = "G^T G singular"
    M_NOT_PD = "M not positive definite"
    MD_NOT_PD = "M_d not positive definite"
    NOT_FINITE = "a term is not finite"

    @property
    def validity_only(self) -> bool:
        """True when the law is still defined there but ``H_d`` is no energy function (M_d not > 0)."""
        return self is Kind.MD_NOT_PD


#: The order in which an edge's reasons are listed (the most telling first).
_PRIORITY = (
    Kind.TRIG_POLE, Kind.LOG, Kind.ROOT, Kind.INVERSE_TRIG, Kind.DENOMINATOR, Kind.M_SINGULAR, Kind.MD_SINGULAR,
    Kind.GTG_SINGULAR, Kind.M_NOT_PD, Kind.MD_NOT_PD, Kind.NOT_FINITE,
)


@dataclass(frozen=True)
class Reason:
    """One cause of an edge.

    Attributes
    ----------
    kind : Kind
    term : str
        The term of the law it comes from (``M``, ``M_d``, ``z_1``, ``grad z_1``, ``J2``, ...).
    expression : str
        The expression that vanishes, leaves its range or is the matrix (sympy's text of a
        sympy object, never file text), e.g. ``cos(q2)``.
    function : str
        The function whose argument it is (``sec``, ``log``, ``sqrt``, ...), or "".
    """

    kind: Kind
    term: str
    expression: str
    function: str = ""

    def __repr__(self) -> str:
        """``Reason('sec pole of z_1: cos(q2) = 0')``, at most 200 characters."""
        return short_repr("Reason", [], lead=self.describe)

    @property
    def describe(self) -> str:
        """E.g. ``sec pole of z_1: cos(q2) = 0``."""
        k = self.kind
        if k is Kind.TRIG_POLE:
            return f"{self.function} pole of {self.term}: {self.expression} = 0"
        if k is Kind.DENOMINATOR:
            return f"zero denominator of {self.term}: {self.expression} = 0"
        if k is Kind.LOG:
            return f"log argument of {self.term} <= 0: {self.expression}"
        if k is Kind.ROOT:
            return f"{self.function} of a negative number in {self.term}: {self.expression} < 0"
        if k is Kind.INVERSE_TRIG:
            return f"{self.function} argument out of range in {self.term}: {self.expression}"
        if k in (Kind.M_SINGULAR, Kind.MD_SINGULAR, Kind.GTG_SINGULAR):
            return f"{k.value}: det {self.term} = 0"
        if k in (Kind.M_NOT_PD, Kind.MD_NOT_PD):
            how = f"its {self.expression} reaches 0" if self.expression else "its smallest eigenvalue reaches 0"
            return f"{self.term} not positive definite ({how})"
        return "a term of the law is not finite"


@dataclass(frozen=True)
class Bound:
    """One side of a coordinate's interval.

    Attributes
    ----------
    value : float or None
        The coordinate's value at the edge; None when no edge was found within the scan range.
    exact : str or None
        Its closed form (sympy's text, e.g. ``pi/2``, ``-acos(4/5)``) when one was verified.
    reasons : tuple of Reason
        What happens there (all the causes that meet at this edge).
    """

    value: float | None
    exact: str | None
    reasons: tuple[Reason, ...]

    def __repr__(self) -> str:
        """``Bound(1.5708, exact='pi/2', reason='sec pole of z_1: cos(q2) = 0', reasons=6)``, at most 200 characters."""
        return short_repr("Bound", [
            ("exact", self.exact), ("reason", self.reasons[0].describe if self.reasons else None),
            ("reasons", len(self.reasons) or None),
        ], lead=self.value)  # fmt: skip

    @property
    def found(self) -> bool:
        """An edge within the scan range."""
        return self.value is not None

    @property
    def validity_only(self) -> bool:
        """The law is defined at this edge; only M_d > 0 is lost."""
        return bool(self.reasons) and all(r.kind.validity_only for r in self.reasons)


@dataclass(frozen=True)
class AxisDomain:
    """The interval of one coordinate around q_d (the others at q_d)."""

    coordinate: str
    qd: float
    lo: Bound
    hi: Bound

    def __repr__(self) -> str:
        """``AxisDomain('q2', lo='-pi/2', hi='pi/2')``, at most 200 characters."""

        def side(b: Bound) -> object:
            return b.exact if b.exact is not None else b.value

        return short_repr("AxisDomain", [("qd", self.qd), ("lo", side(self.lo)), ("hi", side(self.hi))], lead=self.coordinate)


class BoxStatus(Enum):
    """What the sample of the axis-aligned box found."""

    CLEAN = "clean"  #: every sampled point is inside the law's domain
    SHRUNK = "shrunk"  #: a sampled point off the axes was not: the box is shrunk about q_d until the sample is clean
    UNRESOLVED = "unresolved"  #: shrinking did not give a clean sample within SHRINK_ROUNDS


@dataclass(frozen=True)
class LawDomain:
    """The law's domain around q_d: per coordinate an interval, and the box they span.

    Attributes
    ----------
    axes : tuple of AxisDomain
        One per coordinate, from the axis scans.
    scan_range : float
        Each axis was scanned over ``q_d +- scan_range``.
    box_status : BoxStatus
    box_scale : float
        The box is the axis intervals scaled about q_d by this factor (1 unless shrunk).
    box_samples : int
        Points of the box's sample.
    off_axis : tuple of float or None
        The first sampled point outside the domain (before shrinking), if any.
    off_axis_reason : str or None
        What failed there.
    at_qd : tuple of Reason
        Sites already violated at q_d itself while the law's terms are finite there (e.g. a
        removable ``sin(q)/q``): the exported code divides by zero at those points.
    """

    axes: tuple[AxisDomain, ...]
    scan_range: float
    box_status: BoxStatus
    box_scale: float
    box_samples: int
    off_axis: tuple[float, ...] | None
    off_axis_reason: str | None
    at_qd: tuple[Reason, ...] = ()

    def __repr__(self) -> str:
        """``LawDomain('-pi/2 (-1.5708) < q2 < pi/2 (1.5708)', box_status=clean)``, at most 200 characters."""
        return short_repr("LawDomain", [("box_status", self.box_status), ("box_scale", self.box_scale if self.box_scale != 1.0 else None)], lead=self.description)

    @property
    def coordinates(self) -> tuple[str, ...]:
        """The coordinates' names."""
        return tuple(a.coordinate for a in self.axes)

    def box(self) -> tuple[tuple[float, float], ...]:
        """The box's ``(lo, hi)`` per coordinate (``-inf``/``inf`` without an edge in the scan range)."""
        out = []
        s = self.box_scale
        # Shrunk: a side without an edge is the scaled scan range (only that much was sampled).
        far = math.inf if self.box_status is BoxStatus.CLEAN else s * self.scan_range
        for a in self.axes:
            lo = a.qd - far if a.lo.value is None else a.qd + s * (a.lo.value - a.qd)
            hi = a.qd + far if a.hi.value is None else a.qd + s * (a.hi.value - a.qd)
            out.append((lo, hi))
        return tuple(out)

    @property
    def bounded(self) -> bool:
        """Some coordinate has an edge."""
        return any(a.lo.found or a.hi.found for a in self.axes)

    def inside(self, Q: FloatArray) -> FloatArray:
        """Rows of ``Q`` (N x n coordinates) strictly inside the box (the region's Domain protocol)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        ok = np.ones(Q.shape[0], dtype=bool)
        for j, (lo, hi) in enumerate(self.box()):
            ok &= (Q[:, j] > lo) & (Q[:, j] < hi)
        return ok

    def as_dict(self) -> dict[str, object]:
        """The JSON object of the ``domain`` key (schema ``idapbc.check/1``, additive)."""

        def side(b: Bound) -> dict[str, object] | None:
            if b.value is None:
                return None
            return {
                "value": b.value, "exact": b.exact, "validity_only": b.validity_only,
                "reasons": [{"kind": r.kind.name.lower(), "term": r.term, "text": r.describe} for r in b.reasons],
            }  # fmt: skip

        box = self.box()
        return {
            "box": [
                {"coordinate": a.coordinate, "q_d": a.qd, "lo": None if math.isinf(lo) else lo, "hi": None if math.isinf(hi) else hi}
                for a, (lo, hi) in zip(self.axes, box, strict=True)
            ],
            "axes": [{"coordinate": a.coordinate, "lo": side(a.lo), "hi": side(a.hi)} for a in self.axes],
            "scan_range": self.scan_range,
            "box_status": self.box_status.value,
            "box_scale": self.box_scale,
            "box_samples": self.box_samples,
            "off_axis": None if self.off_axis is None else {"q": list(self.off_axis), "reason": self.off_axis_reason},
            "at_q_d": [r.describe for r in self.at_qd],
            "text": self.description,
        }

    @property
    def description(self) -> str:
        """The box in one line, e.g. ``-pi/2 < q2 < pi/2`` (what ``region`` names)."""
        return box_text(self)


def bound_text(b: Bound, scale: float, qd: float) -> str:
    """A bound as ``pi/2 (1.5708)``, or its scaled float when the box was shrunk."""
    from ..base.fmt import fmt_num

    if b.value is None:
        return "none"
    if scale != 1.0:
        return fmt_num(qd + scale * (b.value - qd))
    return f"{b.exact} ({fmt_num(b.value)})" if b.exact is not None and b.exact != fmt_num(b.value) else fmt_num(b.value)


def box_text(d: LawDomain) -> str:
    """The box's bounded coordinates as ``lo < q < hi`` joined by ``, `` ("no edge" when none)."""
    from ..base.fmt import fmt_num

    if d.box_status is not BoxStatus.CLEAN:  # shrunk about q_d: the box's numbers
        return ", ".join(f"{fmt_num(lo)} < {a.coordinate} < {fmt_num(hi)}" for a, (lo, hi) in zip(d.axes, d.box(), strict=True))
    parts = []
    for a in d.axes:
        if not (a.lo.found or a.hi.found):
            continue
        lo = "" if not a.lo.found else f"{bound_text(a.lo, d.box_scale, a.qd)} < "
        hi = "" if not a.hi.found else f" < {bound_text(a.hi, d.box_scale, a.qd)}"
        parts.append(f"{lo}{a.coordinate}{hi}")
    return ", ".join(parts) if parts else f"no edge within q_d +- {d.scan_range:.4g} on any axis"


# ---------------------------------------------------------------------------
# Sites
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Site:
    reason: Reason
    expr: sp.Expr  # the margin: the law needs expr > 0 (sign-free kinds are normalized by their sign at q_d)
    signed: bool  # True: only expr != 0 is needed (normalize by its sign at q_d)


_POLES = {sp.sec: ("sec", sp.cos), sp.tan: ("tan", sp.cos), sp.csc: ("csc", sp.sin), sp.cot: ("cot", sp.sin)}


def _strip_powers(b: sp.Expr) -> sp.Expr:
    while isinstance(b, sp.Pow) and b.exp.is_Integer and int(b.exp) > 0:
        b = b.base
    return b


def _expanded_det(X: sp.Matrix) -> sp.Expr | None:
    """det X, expanded (so that cancelling terms cancel exactly); None when too large to handle."""
    det = X.det(method="berkowitz")
    if sp.count_ops(det) > 4 * MAX_EXACT_OPS:
        return None
    out = sp.expand(det)
    return out if sp.count_ops(out) <= 4 * MAX_EXACT_OPS else det


def _sites_of(e: sp.Expr, term: str, q: Sequence[sp.Symbol]) -> list[_Site]:
    """The sites of one entry of a block (its tree, walked once)."""
    qs = set(q)
    out: list[_Site] = []

    def depends(x: sp.Expr) -> bool:
        return bool(x.free_symbols & qs)

    for node in sp.preorder_traversal(e):
        if isinstance(node, sp.Pow) and node.base is not sp.E:
            b, x = node.base, node.exp
            if not depends(b):
                continue
            if x.is_Integer and int(x) < 0:
                for f in sp.Mul.make_args(_strip_powers(b)):
                    f = _strip_powers(f)
                    if depends(f):
                        out.append(_Site(Reason(Kind.DENOMINATOR, term, str(f)), f, True))
            elif not x.is_Integer:
                fn = "sqrt" if x in (sp.S.Half, -sp.S.Half) else "fractional power"
                out.append(_Site(Reason(Kind.ROOT, term, str(b), fn), b, False))
                if x.is_negative:
                    out.append(_Site(Reason(Kind.DENOMINATOR, term, str(b)), b, True))
        elif isinstance(node, sp.log):
            a = node.args[0]
            if depends(a):
                out.append(_Site(Reason(Kind.LOG, term, str(a), "log"), a, False))
        elif type(node) in _POLES:
            name, f = _POLES[type(node)]
            if depends(node.args[0]):
                c = f(node.args[0])
                out.append(_Site(Reason(Kind.TRIG_POLE, term, str(c), name), c, True))
        elif isinstance(node, (sp.asin, sp.acos, sp.atanh)) and depends(node.args[0]):
            a = node.args[0]
            out.append(_Site(Reason(Kind.INVERSE_TRIG, term, f"|{a}| < 1", type(node).__name__), 1 - a**2, False))
        elif isinstance(node, sp.acosh) and depends(node.args[0]):
            a = node.args[0]
            out.append(_Site(Reason(Kind.INVERSE_TRIG, term, f"{a} >= 1", "acosh"), a - 1, False))
    return out


_TERM = {"Mq": "M", "dM": "dM/dq", "gradV": "grad V", "G": "G", "J2": "J2"}


def _sites(terms: LawTerms, q: Sequence[sp.Symbol], p: Sequence[sp.Symbol]) -> list[_Site]:
    md = "M_d^-1" if terms.md_inverse else "M_d"
    order = ["Mq", "Mdx", "z", "G", "gradV", "J2", "dM", "dMdx", "gz"]
    blocks = sorted(terms.blocks, key=lambda b: order.index(b.name))
    nq = len(q)
    p0 = dict.fromkeys(p, sp.S.Zero)
    seen: set[tuple[Kind, sp.Expr]] = set()
    out: list[_Site] = []
    for b in blocks:
        for k, e in enumerate(b.entries):
            if b.name == "z":
                term = f"z_{k + 1}"
            elif b.name == "gz":
                term = f"grad z_{k // nq + 1}"
            elif b.name == "Mdx":
                term = md
            elif b.name == "dMdx":
                term = f"d{md}/dq"
            else:
                term = _TERM[b.name]
            for s in _sites_of(e, term, q):
                ex = s.expr.xreplace(p0) if s.expr.free_symbols & set(p) else s.expr
                if not ex.free_symbols & set(q):
                    continue
                key = (s.reason.kind, ex)
                if key in seen or (s.signed and (s.reason.kind, -ex) in seen):
                    continue
                seen.add(key)
                out.append(_Site(s.reason, ex, s.signed))
    # M and M_d (or M_d^-1) positive definite: their leading principal minors > 0 (the last,
    # the determinant, = 0 where the law's solves are singular); det G^T G != 0.
    qset = set(q)
    if nq <= MAX_MINOR_N:
        for singular, not_pd, term, X in ((Kind.M_SINGULAR, Kind.M_NOT_PD, "M", terms.M), (Kind.MD_SINGULAR, Kind.MD_NOT_PD, md, terms.Md_x)):
            for k in range(1, nq + 1):
                minor = _expanded_det(X[:k, :k])
                if minor is None or not minor.free_symbols & qset:
                    continue
                kind = singular if k == nq else not_pd
                what = "det" if k == nq else f"leading minor {k}"
                out.append(_Site(Reason(kind, term, what), minor, False))
    G = terms.G
    if G.free_symbols & qset and G.shape[1] <= MAX_MINOR_N:
        det = _expanded_det(G.T * G)
        if det is not None and det.free_symbols & qset:
            out.append(_Site(Reason(Kind.GTG_SINGULAR, "G^T G", "det"), det, True))
    return out


# ---------------------------------------------------------------------------
# Numbers
# ---------------------------------------------------------------------------


def _vector(q: Sequence[sp.Symbol], exprs: Sequence[sp.Expr]) -> Callable[[FloatArray], FloatArray]:
    """``F(Q)``: the expressions at the rows of Q (N x n), as an N x len(exprs) float array (nan off the reals)."""
    if not exprs:
        return lambda Q: np.zeros((np.asarray(Q).shape[0], 0))
    f = numeric_function(list(q), list(exprs), modules="numpy", cse=True)

    def F(Q: FloatArray) -> FloatArray:
        Q = np.asarray(Q, dtype=float)
        N = Q.shape[0]
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            vals = f(*Q.T)
            out = np.empty((N, len(exprs)))
            for k, v in enumerate(vals):
                a = np.broadcast_to(np.asarray(v), (N,))
                if np.iscomplexobj(a):
                    a = np.where(np.abs(a.imag) == 0, a.real, np.nan)
                out[:, k] = a
        return out

    return F


@dataclass(frozen=True)
class _Checks:
    """The vectorized test of every condition: ``ok(Q)`` is N x (number of conditions) booleans."""

    reasons: tuple[Reason, ...]
    ok: Callable[[FloatArray], FloatArray]
    #: The sign-normalized margins of the sites that only need to be nonzero (N x sites; other columns nan).
    touching: Callable[[FloatArray], FloatArray]


def _checks(terms: LawTerms, sites: list[_Site], q: Sequence[sp.Symbol], p: Sequence[sp.Symbol], qd: FloatArray) -> _Checks:
    n = len(q)
    margins = _vector(q, [s.expr for s in sites])
    signs = np.sign(margins(qd[None, :])[0])
    signs = np.where([s.signed for s in sites], signs, 1.0) if sites else signs
    ones = dict.fromkeys(p, sp.S.One)
    entries = [e.xreplace(ones) for b in terms.blocks for e in b.entries]
    blocks = _vector(q, entries)
    md = "M_d^-1" if terms.md_inverse else "M_d"
    eig = n > MAX_MINOR_N
    # Up to MAX_MINOR_N, M and M_d are decided by their minors (sites): no eigenvalues.
    matrices = _vector(q, [*terms.M, *terms.Md_x]) if eig else None
    reasons = (
        *(s.reason for s in sites),
        Reason(Kind.NOT_FINITE, "the law's terms", ""),
        *((Reason(Kind.M_NOT_PD, "M", ""), Reason(Kind.MD_NOT_PD, md, "")) if eig else ()),
    )

    def ok(Q: FloatArray) -> FloatArray:
        Q = np.atleast_2d(Q)
        N = Q.shape[0]
        m = margins(Q) * signs[None, :]
        finite = np.all(np.isfinite(blocks(Q)), axis=1)
        with np.errstate(invalid="ignore"):
            cols = [m > 0, finite[:, None]]
            if matrices is not None:
                mats = matrices(Q)
                eA = _min_eig(mats[:, : n * n].reshape(N, n, n))
                eB = _min_eig(mats[:, n * n :].reshape(N, n, n))
                cols += [(eA > 0)[:, None], (eB > 0)[:, None]]
        return np.concatenate(cols, axis=1)

    signed = np.array([s.signed for s in sites], dtype=bool)

    def touching(Q: FloatArray) -> FloatArray:
        m = margins(np.atleast_2d(Q)) * signs[None, :]
        return np.where(signed[None, :], m, np.nan)

    return _Checks(reasons, ok, touching)


def _min_eig(A: FloatArray) -> FloatArray:
    """The smallest eigenvalue of the symmetric part of each matrix of a stack (nan where not finite)."""
    out = np.full(A.shape[0], np.nan)
    good = np.all(np.isfinite(A), axis=(1, 2))
    if np.any(good):
        out[good] = np.linalg.eigvalsh(0.5 * (A[good] + A[good].transpose(0, 2, 1)))[:, 0]
    return out


def _points(qd: FloatArray, j: int, t: FloatArray) -> FloatArray:
    Q = np.tile(qd, (t.size, 1))
    Q[:, j] += t
    return Q


def _edges(checks: _Checks, qd: FloatArray, j: int, direction: float) -> list[tuple[float, int]]:
    """The first violation of each condition along axis j in one direction: (offset t, condition index)."""
    t = direction * SCAN_RANGE * np.arange(1, SCAN_POINTS + 1) / SCAN_POINTS
    ok = checks.ok(_points(qd, j, t))
    conds, lo, hi = [], [], []
    for c in range(ok.shape[1]):
        bad = np.flatnonzero(~ok[:, c])
        if bad.size == 0:
            continue
        k = int(bad[0])
        conds.append(c)
        lo.append(0.0 if k == 0 else float(t[k - 1]))
        hi.append(float(t[k]))
    # Every condition's bracket is refined at once, by a SPLIT-ary search: each step
    # evaluates all conditions at SPLIT - 1 points inside every live bracket (one call;
    # a condition's value at a point does not depend on the other points), and the
    # bracket becomes the cell before the first failing point.  A bracket stops when no
    # double lies strictly inside it; it shrinks SPLIT-fold a step, so a scan cell of
    # 1.5e-3 needs about 9 steps where bisection took about 43.
    a, b = np.array(lo), np.array(hi)
    cols = np.array(conds, dtype=int)
    frac = np.arange(1, SPLIT) / SPLIT
    for _ in range(BISECTIONS):
        inner = a[:, None] + (b - a)[:, None] * frac[None, :]
        live = np.flatnonzero(np.any((inner != a[:, None]) & (inner != b[:, None]), axis=1))
        if live.size == 0:
            break
        pts = inner[live].ravel()
        res = checks.ok(_points(qd, j, pts))[np.arange(pts.size), np.repeat(cols[live], SPLIT - 1)]
        good = res.reshape(live.size, SPLIT - 1)
        # ends: [a, inner..., b]; a is good and b is bad; the first bad point closes the bracket
        grid = np.concatenate([a[live, None], inner[live], b[live, None]], axis=1)
        flags = np.concatenate([np.ones((live.size, 1), bool), good, np.zeros((live.size, 1), bool)], axis=1)
        k = np.argmin(flags, axis=1)  # the first bad index (>= 1)
        rows = np.arange(live.size)
        a[live], b[live] = grid[rows, k - 1], grid[rows, k]
    out = [(float(0.5 * (a[i] + b[i])), c) for i, c in enumerate(conds)]
    # A nonzero-only site (a denominator, a pole) can touch 0 without changing sign (a double
    # root such as 1 + cos q at q = pi): a grid minimum refined by golden section that reaches
    # 0 to TOUCH_ZERO of the margin's size is an edge too.
    first = {c: abs(tt) for tt, c in out}
    m = checks.touching(_points(qd, j, t))
    with np.errstate(invalid="ignore"):
        for c in range(m.shape[1]):
            col = m[:, c]
            if not np.any(np.isfinite(col)):
                continue
            scale = float(np.nanmax(np.abs(col)))
            inner = np.flatnonzero((col[1:-1] <= col[:-2]) & (col[1:-1] <= col[2:]) & (col[1:-1] > 0) & (col[1:-1] < 1e-3 * scale)) + 1
            def at(v: float, c: int = c) -> float:
                return float(checks.touching(_points(qd, j, np.array([v])))[0, c])

            for k in (int(i) for i in inner):
                if abs(float(t[k])) >= first.get(c, math.inf):
                    break
                x = _golden(at, float(t[k - 1]), float(t[k + 1]))
                if at(x) <= TOUCH_ZERO * scale:
                    out = [(tt, cc) for tt, cc in out if cc != c] + [(x, c)]
                    break
    return out


def _golden(f: Callable[[float], float], a: float, b: float) -> float:
    """The minimum of f on [a, b] by golden-section search (deterministic, to a double's resolution)."""
    g = (math.sqrt(5) - 1) / 2
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(BISECTIONS * 2):
        if not (abs(b - a) > 1e-15 * max(1.0, abs(a))):
            break
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


# ---------------------------------------------------------------------------
# Exact edges
# ---------------------------------------------------------------------------


def _candidates(x: float) -> list[sp.Expr]:
    """Closed forms near the coordinate value x: k pi / d, +-acos(r) + 2 pi k (r or r^2 rational), r, +-sqrt(r)."""
    out: list[sp.Expr] = []

    def rat(v: float, den: int) -> sp.Rational | None:
        f = Fraction(v).limit_denominator(den)
        return sp.Rational(f.numerator, f.denominator) if abs(float(f) - v) < MATCH * max(1.0, abs(v)) else None

    r = rat(x / math.pi, 24)
    if r is not None:
        out.append(r * sp.pi)
    c = math.cos(x)
    for base in filter(None, [rat(c, 1000)]):
        out += [s * sp.acos(base) + 2 * k * sp.pi for k in (0, -1, 1) for s in (1, -1)]
    c2 = rat(c * c, 1000)
    if c2 is not None and c2 > 0:
        out += [s * sp.acos(sgn * sp.sqrt(c2)) + 2 * k * sp.pi for k in (0, -1, 1) for s in (1, -1) for sgn in (1, -1)]
    for v in filter(None, [rat(x, 1000)]):
        out.append(v)
    x2 = rat(x * x, 1000)
    if x2 is not None and x2 > 0:
        out += [sp.sqrt(x2), -sp.sqrt(x2)]
    return out


def _exact_edge(site: _Site, q: Sequence[sp.Symbol], qd_exact: Sequence[sp.Expr], j: int, x: float) -> sp.Expr | None:
    """A closed form of the coordinate value x at which the site's expression vanishes (verified), or None."""
    if sp.count_ops(site.expr) > MAX_EXACT_OPS:
        return None
    subs = {s: v for i, (s, v) in enumerate(zip(q, qd_exact, strict=True)) if i != j}
    f = site.expr.xreplace(subs)
    for cand in _candidates(x):
        if abs(float(cand) - x) > MATCH * max(1.0, abs(x)):
            continue
        try:
            v = f.xreplace({q[j]: cand})
            if v.has(sp.nan, sp.zoo):  # 0/0 at the candidate: the numerator must vanish there
                v = sp.fraction(sp.together(f))[0].xreplace({q[j]: cand})
            if v == 0 or abs(complex(sp.N(v, VERIFY_DIGITS + 10))) < 10.0 ** (-VERIFY_DIGITS):
                return sp.nsimplify(cand) if cand.is_Rational else cand
        except (TypeError, ValueError, ZeroDivisionError, OverflowError):
            continue
    return None


# ---------------------------------------------------------------------------
# The domain
# ---------------------------------------------------------------------------


def _bound(
    edges: list[tuple[float, int]], checks: _Checks, sites: list[_Site], q: Sequence[sp.Symbol],
    qd_exact: Sequence[sp.Expr], qd: FloatArray, j: int,
) -> Bound:  # fmt: skip
    if not edges:
        return Bound(None, None, ())
    ns = len(sites)
    site_t = [abs(t) for t, c in edges if c < ns]
    num_t = [abs(t) for t, c in edges if c >= ns]
    ts = min(site_t) if site_t else math.inf
    tn = min(num_t) if num_t else math.inf
    sign = math.copysign(1.0, edges[0][0])
    if not site_t or tn < ts - NUMERIC_MERGE * max(1.0, ts):  # a numeric edge no site explains
        near = [(t, c) for t, c in edges if c >= ns and abs(t) - tn <= SAME_EDGE * max(1.0, tn)]
        return Bound(float(qd[j] + sign * tn), None, tuple(checks.reasons[c] for _, c in sorted(near, key=lambda e: e[1])))
    # The site edges within NUMERIC_MERGE of the first are one edge: near a 0/0 or a degenerate
    # eigenvalue the doubles round early, by far less than that.
    tol = NUMERIC_MERGE * max(1.0, ts)
    near = sorted(((t, c) for t, c in edges if abs(t) <= ts + tol), key=lambda e: e[1])
    exacts = []
    for t, c in near:
        if c < ns:
            e = _exact_edge(sites[c], q, qd_exact, j, float(qd[j] + t))
            if e is not None and abs(abs(float(e) - qd[j]) - ts) <= tol:
                exacts.append(e)
    exact = min(exacts, key=lambda e: abs(float(e) - qd[j])) if exacts else None
    value = float(exact) if exact is not None else float(qd[j] + sign * ts)
    reasons = sorted({checks.reasons[c]: c for _, c in near}.items(), key=lambda rc: (_PRIORITY.index(rc[0].kind), rc[1]))
    return Bound(value, None if exact is None else str(exact), tuple(r for r, _ in reasons))


def _sample_box(axes: Sequence[AxisDomain], qd: FloatArray, scale: float) -> FloatArray:
    n = len(axes)
    k = max(3, int(round(BOX_SAMPLES ** (1.0 / n))))
    grids = []
    for a in axes:
        lo = -SCAN_RANGE if a.lo.value is None else a.lo.value - a.qd
        hi = SCAN_RANGE if a.hi.value is None else a.hi.value - a.qd
        # just inside the edges: the axis edges themselves are outside by construction
        grids.append(a.qd + scale * (1 - 1e-6) * np.linspace(lo, hi, k))
    mesh = np.meshgrid(*grids, indexing="ij")
    return np.stack([g.ravel() for g in mesh], axis=1)


def law_domain(system: System) -> LawDomain:
    """The law's domain around q_d of a system without free parameters (see the module's description).

    Parameters
    ----------
    system
        A built system; the corrected law ``u - C (q - q_d)`` has the same domain (C is constant).

    Returns
    -------
    LawDomain
    """
    step("law's domain")
    s = with_annihilator(system)
    terms = law_terms(s)
    q, p = list(s.q), list(s.p)
    qd = np.array(s.qd_floats(), dtype=float)
    qd_exact = [v.xreplace(s.param_values) for v in s.qd]
    sites = _sites(terms, q, p)
    checks = _checks(terms, sites, q, p, qd)
    at0 = checks.ok(qd[None, :])[0]
    at_qd = tuple(checks.reasons[c] for c in range(len(sites)) if not at0[c])
    if at_qd:  # sites violated at q_d itself: reported, left out of the scan
        keep = [c for c in range(len(sites)) if at0[c]]
        sites = [sites[c] for c in keep]
        checks = _checks(terms, sites, q, p, qd)
    axes = []
    for j, name in enumerate(s.q):
        lo = _bound(_edges(checks, qd, j, -1.0), checks, sites, q, qd_exact, qd, j)
        hi = _bound(_edges(checks, qd, j, 1.0), checks, sites, q, qd_exact, qd, j)
        axes.append(AxisDomain(str(name), float(qd[j]), lo, hi))
    status, scale, off, off_reason = BoxStatus.CLEAN, 1.0, None, None
    P = _sample_box(axes, qd, scale)
    for rnd in range(SHRINK_ROUNDS + 1):
        ok = checks.ok(P)
        bad = ~np.all(ok, axis=1)
        if not np.any(bad):
            break
        if off is None:
            i = int(np.flatnonzero(bad)[0])
            off = tuple(float(v) for v in P[i])
            off_reason = "; ".join(checks.reasons[c].describe for c in np.flatnonzero(~ok[i]))
        if rnd == SHRINK_ROUNDS:
            status = BoxStatus.UNRESOLVED
            break
        lo_half = np.array([a.qd - a.lo.value if a.lo.value is not None else SCAN_RANGE for a in axes])
        hi_half = np.array([a.hi.value - a.qd if a.hi.value is not None else SCAN_RANGE for a in axes])
        D = P[bad] - qd
        r = np.max(np.abs(D) / np.where(D < 0, lo_half, hi_half), axis=1)
        scale = 0.9 * float(np.min(r))
        status = BoxStatus.SHRUNK
        P = _sample_box(axes, qd, scale)
    return LawDomain(tuple(axes), SCAN_RANGE, status, scale, int(P.shape[0]), off, off_reason, at_qd)
