"""The pieces a :class:`~idapbc_cli.model.system.System` is made of that both of its routes share.

A system file (:mod:`idapbc_cli.model.system`) and sympy objects
(:mod:`idapbc_cli.model.fromsympy`) build the same System; this module owns what
both need below it: the invariant record and the range of the gains.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import sympy as sp

from ..base.errors import Position

__all__ = ["MAX_GAIN", "MAX_MAGNITUDE", "Invariant", "kv_beyond_range"]


@dataclass(frozen=True)
class Invariant:
    """One invariant z_i(q) of PDE (6) and the gain of its term in (7)."""

    expr: sp.Expr
    gain: str
    text: str
    pos: Position


#: Largest gain a file may give (the closed loop is decided in double precision).
MAX_GAIN = 1e12
#: Largest magnitude of a value at q_d (entries of the matrices, V, z, gains).
MAX_MAGNITUDE = 1e100


def kv_beyond_range(Kv: sp.MatrixBase, values: Mapping[sp.Symbol, sp.Expr]) -> list[tuple[int, int, sp.Expr]]:
    """Entries of the damping gain Kv beyond ``MAX_GAIN``, with their values.

    Kv is a gain of the law like the k_i, so a file's or the API's Kv has the
    limit of the gains and of ``--kv`` (:func:`idapbc_cli.model.gains.damping_option`).
    Entries that still hold free parameters are judged once those have values.
    """
    out = []
    for i in range(Kv.rows):
        for j in range(Kv.cols):
            v = Kv[i, j].xreplace(dict(values))
            if v.free_symbols:
                continue
            try:
                size = abs(complex(sp.N(v, 30)))
            except (TypeError, ValueError):
                continue  # not a number: the checks of finite real values report it
            if math.isfinite(size) and size > MAX_GAIN:  # zoo, nan: the model check Kv_pd says so
                out.append((i, j, v))
    return out
