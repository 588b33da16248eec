"""The model terms of the control law (3): one definition for ``simulate`` and ``controller``.

This module owns which arrays of the model the law evaluates, their names, order
and shapes, and that each of their numbers is a double::

    u(q, p) = (G^T G)^-1 G^T (grad_q H - M_d M^-1 grad_q H_d + J2 M_d^-1 p)
              - Kv G^T M_d^-1 p - C (q - q_d)

with ``H = 1/2 p^T M^-1 p + V``, ``H_d = 1/2 p^T M_d^-1 p + V_dh`` and
``V_dh = sum_i k_i/2 (z_i - z_i*)^2`` (7).  The blocks are, with the
parameters substituted exactly, ``M``, ``dM/dq_j``, ``M_d`` (or ``M_d^-1``,
whichever the file gives) and its derivatives, ``grad V``, ``G``, the
invariants ``z``, their gradients and ``J2``.  :mod:`idapbc_cli.analysis.simulate`
lambdifies them and :mod:`idapbc_cli.design.controller` prints them as code; both
assemble the rest of the law numerically with small linear solves.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..base.errors import Problem, SpecError
from ..base.exact import as_expr
from ..model.system import System

__all__ = ["Block", "LawTerms", "law_terms"]

#: The largest finite double: a number of the law beyond it cannot be evaluated.
DOUBLE_MAX = 1.7976931348623157e308


@dataclass(frozen=True)
class Block:
    """One array of the model that the law evaluates (row-major, flat).

    Attributes
    ----------
    name : str
        ``Mq``, ``dM`` (``dM[j] = dM/dq_j``), ``Mdx`` (M_d or M_d^-1), ``dMdx``,
        ``gradV``, ``G``, ``z``, ``gz`` (``gz[i, j] = dz_i/dq_j``) or ``J2``.
    shape : tuple of int
        Its shape.
    entries : tuple of sympy.Expr
        Its entries, row-major, in the coordinates (and for ``J2`` the momenta).
    key : str
        The key of the system file the block comes from (for messages).
    """

    name: str
    shape: tuple[int, ...]
    entries: tuple[sp.Expr, ...]
    key: str


@dataclass(frozen=True)
class LawTerms:
    """The blocks of the law of one system, parameters substituted.

    Attributes
    ----------
    md_inverse : bool
        True when ``Mdx`` is M_d^-1 (the file gives ``Md_inv``), False for M_d.
    blocks : tuple of Block
        ``Mq, dM, Mdx, dMdx, gradV, G, z, gz`` in this order, then ``J2`` when
        the system has one.
    M, V, G, Md_x, J2, zs
        The same terms as sympy objects (for the LaTeX export).
    z_star : tuple of sympy.Expr
        ``z_i(q_d)``, exact.
    z_star_floats : tuple of float
        ``z_i(q_d)`` as doubles (each finite).
    """

    md_inverse: bool
    blocks: tuple[Block, ...]
    M: sp.Matrix
    V: sp.Expr
    G: sp.Matrix
    Md_x: sp.Matrix
    J2: sp.Matrix | None
    zs: tuple[sp.Expr, ...]
    z_star: tuple[sp.Expr, ...]
    z_star_floats: tuple[float, ...]

    @property
    def q_blocks(self) -> tuple[Block, ...]:
        """The blocks that depend on q only (all but ``J2``)."""
        return tuple(b for b in self.blocks if b.name != "J2")

    def block(self, name: str) -> Block | None:
        """The block called ``name`` (None when absent, e.g. ``J2``)."""
        return next((b for b in self.blocks if b.name == name), None)


def law_terms(system: System) -> LawTerms:
    """The blocks of the law of ``system`` (which has no free parameters).

    Parameters
    ----------
    system
        A built system; its parameter values are substituted exactly.

    Returns
    -------
    LawTerms
        In the system's own symbols ``q`` and ``p``.

    Raises
    ------
    SpecError
        When a block holds ``zoo`` or ``nan`` (a division by zero once the
        parameters are substituted), or a number of a block is beyond the range of a double (e.g. the
        coefficient 4e400 of ``(q2/eps)**4`` with a tiny ``eps``): neither the
        integrator nor the exported code could evaluate the law.  Located at the
        file key the block comes from, when the file gives it.
    """
    s = system
    pv = s.param_values
    q = s.q
    n, m = s.n, s.m

    def g(e: sp.Basic) -> sp.Basic:
        return e.xreplace(pv)

    M = sp.Matrix(g(s.M))
    md_inverse = s.Md_inv is not None
    md_key = "Md_inv" if md_inverse else "Md"
    Md_x = sp.Matrix(g(s.Md_inv if md_inverse else s.Md))  # type: ignore[arg-type]
    V = g(s.V)
    G = sp.Matrix(g(s.G))
    zs = tuple(g(inv.expr) for inv in s.invariants)
    J2 = sp.Matrix(g(s.J2)) if s.J2 is not None else None

    def flat(X: sp.Matrix) -> tuple[sp.Expr, ...]:
        return tuple(X)

    blocks = [
        Block("Mq", (n, n), flat(M), "M"),
        Block("dM", (n, n, n), tuple(e for x in q for e in flat(M.diff(x))), "M"),
        Block("Mdx", (n, n), flat(Md_x), md_key),
        Block("dMdx", (n, n, n), tuple(e for x in q for e in flat(Md_x.diff(x))), md_key),
        Block("gradV", (n,), tuple(sp.diff(V, x) for x in q), "V"),
        Block("G", (n, m), flat(G), "G"),
        Block("z", (len(zs),), zs, "invariants"),
        Block("gz", (len(zs), n), tuple(sp.diff(z, x) for z in zs for x in q), "invariants"),
    ]
    if J2 is not None:
        blocks.append(Block("J2", (n, n), flat(J2), "J2"))
    _require_doubles(s, blocks)
    qd = dict(zip(q, (g(v) for v in s.qd), strict=True))
    z_star = tuple(z.xreplace(qd) for z in zs)
    return LawTerms(md_inverse, tuple(blocks), M, V, G, Md_x, J2, zs, z_star, _z_star_floats(s, z_star))


def _z_star_floats(system: System, z_star: tuple[sp.Expr, ...]) -> tuple[float, ...]:
    """``z_i(q_d)`` as doubles; V_dh (7) needs each to be a finite real number."""
    out = []
    for i, z in enumerate(z_star):
        try:
            v = complex(sp.N(z, 30))
        except (TypeError, ValueError, OverflowError):
            v = complex("nan")
        if v.imag != 0 or not abs(v.real) <= DOUBLE_MAX:
            pos = system.spec.invariants[i].pos if i < len(system.spec.invariants) else None
            raise SpecError([Problem(
                f"invariants[{i + 1}]: z_{i + 1}(q_d) = {z} is not a finite real number, so"
                " V_dh (7) and the control law are undefined at q_d",
                pos if pos is not None else system.spec.key_pos.get("invariants"),
            )])  # fmt: skip
        out.append(v.real)
    return tuple(out)


_WHAT = {
    "Mq": "M", "dM": "dM/dq", "Mdx": "M_d", "dMdx": "dM_d/dq", "gradV": "grad V", "G": "G",
    "z": "the invariants z", "gz": "grad z", "J2": "J2",
}  # fmt: skip


_UNDEFINED = (sp.zoo, sp.nan, sp.oo, -sp.oo)


def _require_doubles(system: System, blocks: list[Block]) -> None:
    """Every number of the blocks is a finite double (a tiny one may round to 0); none is undefined."""
    for b in blocks:
        for raw in b.entries:
            e = as_expr(raw)  # entries come from sympy matrices; numbers pass, no text is parsed
            bad = next((x for x in _UNDEFINED if e.has(x)), None)
            if bad is not None:
                raise SpecError([Problem(
                    f"{b.key}: the control law's term {_WHAT[b.name]} is undefined: it contains {bad}"
                    " (a division by zero once the parameters are substituted)",
                    system.spec.key_pos.get(b.key),
                )])  # fmt: skip
            for num in e.atoms(sp.Number):
                try:
                    ok = abs(float(num)) <= DOUBLE_MAX
                except (OverflowError, TypeError, ValueError):
                    ok = False
                if not ok:
                    shown = str(sp.N(num, 3) if num.is_finite else num).replace("E", "e")
                    pos = system.spec.key_pos.get(b.key)
                    raise SpecError([Problem(
                        f"{b.key}: the control law's term {_WHAT[b.name]} has the number {shown},"
                        " beyond the range of a double (1.8e308): neither simulate nor the exported"
                        " code can evaluate it; rescale the model",
                        pos,
                    )])  # fmt: skip
