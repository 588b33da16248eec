"""The one builder of the linearized closed loop A_cl, in floats (stacks) and in sympy numbers.

docs/method.md, "Linearized closed loop" and "The exactness correction": at
``(q_d, 0)``, with ``dx = (dq, dp)``, the law (3) (minus ``C (q - q_d)`` when
corrected) closed on the plant (1) linearizes to

``A_cl = [[0, M^-1], [-(M_d M^-1 H + D + G C), (P_G J2_0 - G Kv G^T) M_d^-1]]``

with ``H = sum_i k_i alpha_i``, ``D = G_perp^T (G_perp G_perp^T)^-1 Jg``,
``P_G = G (G^T G)^-1 G^T`` and ``J2_0 = J2(q_d, p = 0)``.  The ``J2_0`` term is
the part of ``(G^T G)^-1 G^T J2 M_d^-1 p`` that is linear in p: it vanishes for a
J2 linear in p (every J2 of systems/), not for a constant one.

:func:`assemble` writes this formula once; :func:`closed_loop_matrix` applies it
to float stacks ``(N, ., .)`` (``check`` with N = 1, ``sweep``, the scan) and
:func:`exact_closed_loop` to sympy matrices (``check``'s exact decision).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["assemble", "closed_loop_matrix", "exact_closed_loop"]


class _Stacks:
    """Matrix operations on float stacks ``(N, r, c)``."""

    @staticmethod
    def T(X: Any) -> Any:
        return np.swapaxes(X, -1, -2)

    @staticmethod
    def inv(X: Any) -> Any:
        return np.linalg.solve(X, np.broadcast_to(np.eye(X.shape[-1]), X.shape))

    @staticmethod
    def solve(A: Any, B: Any) -> Any:
        return np.linalg.solve(A, B)

    @staticmethod
    def zeros(like: Any) -> Any:
        return np.zeros_like(like)

    @staticmethod
    def block(Minv: Any, lower_left: Any, lower_right: Any) -> Any:
        N, n, _ = Minv.shape
        A = np.zeros((N, 2 * n, 2 * n))
        A[:, :n, n:] = Minv
        A[:, n:, :n] = lower_left
        A[:, n:, n:] = lower_right
        return A


class _Sympy:
    """The same operations on sympy matrices (exact numbers)."""

    @staticmethod
    def T(X: Any) -> Any:
        return X.T

    @staticmethod
    def inv(X: Any) -> Any:
        return X.inv()

    @staticmethod
    def solve(A: Any, B: Any) -> Any:
        return A.inv() * B

    @staticmethod
    def zeros(like: Any) -> Any:
        import sympy as sp

        return sp.zeros(*like.shape)

    @staticmethod
    def block(Minv: Any, lower_left: Any, lower_right: Any) -> Any:
        import sympy as sp

        n = Minv.shape[0]
        top = sp.Matrix.hstack(sp.zeros(n, n), Minv)
        return sp.Matrix.vstack(top, sp.Matrix.hstack(lower_left, lower_right))


def assemble(
    ops: Any, M: Any, Md: Any, G: Any, Gp: Any, Jg: Any, H: Any, Kv: Any, *, J2: Any = None, C: Any = None
) -> Any:
    """A_cl from its ingredients at q_d, with the operations ``ops`` (float stacks or sympy).

    Parameters
    ----------
    ops
        :class:`_Stacks` or :class:`_Sympy`.
    M, Md, G, Gp, Jg, H, Kv
        Inertia, desired inertia, input matrix, left annihilator ((n - m) rows, may be 0),
        ``d(G_perp grad V)/dq``, ``sum_i k_i alpha_i`` and the damping gain, at q_d.
    J2
        ``J2(q_d, p = 0)``; None when it is zero (the term is then left out, exactly).
    C
        The exactness correction (m x n); None for the law (3) as it is.
    """
    Minv = ops.inv(M)
    Mdinv = ops.inv(Md)
    if Gp.shape[-2] == 0:
        D = ops.zeros(M)
    else:
        D = ops.T(Gp) @ ops.solve(Gp @ ops.T(Gp), Jg)
    stiff = Md @ Minv @ H + D
    if C is not None:
        stiff = stiff + G @ C
    lower_right = -(G @ Kv @ ops.T(G) @ Mdinv)
    if J2 is not None:
        # P_G J2_0 M_d^-1: the p-linear part of G (G^T G)^-1 G^T J2 M_d^-1 p.
        lower_right = lower_right + G @ ops.solve(ops.T(G) @ G, ops.T(G) @ J2) @ Mdinv
    return ops.block(Minv, -stiff, lower_right)


def closed_loop_matrix(
    M: np.ndarray,
    Md: np.ndarray,
    G: np.ndarray,
    Gp: np.ndarray,
    Jg: np.ndarray,
    H: np.ndarray,
    Kv: np.ndarray,
    *,
    J2: np.ndarray | None = None,
    C: np.ndarray | None = None,
) -> np.ndarray:
    """A_cl on float stacks (see :func:`assemble`); no checks of singularity.

    Parameters
    ----------
    M, Md, H : numpy.ndarray, shape (N, n, n)
    G : numpy.ndarray, shape (N, n, m)
    Gp, Jg : numpy.ndarray, shape (N, n - m, n)
    Kv : numpy.ndarray, shape (N, m, m)
    J2 : numpy.ndarray, shape (N, n, n), optional
        ``J2(q_d, p = 0)``; None where it is zero.
    C : numpy.ndarray, shape (N, m, n), optional

    Returns
    -------
    numpy.ndarray, shape (N, 2n, 2n)
    """
    return np.asarray(assemble(_Stacks, M, Md, G, Gp, Jg, H, Kv, J2=J2, C=C))


def exact_closed_loop(cm: Any, gains: Mapping[str, Any], Kv: Any) -> Any:
    """A_cl in sympy numbers from condition matrices (their ``J2`` and ``C`` included), or None.

    ``cm`` is a :class:`~idapbc_cli.analysis.condition.ConditionMatrices` (the paper's law,
    or the corrected one with ``cm.C`` set); ``gains`` exact, ``Kv`` a sympy matrix.
    With rational entries :func:`idapbc_cli.analysis.closed_loop.assess` decides its stability
    exactly.  None when an entry keeps a free symbol, a matrix is singular, or the
    matrices are beyond the size bounds of exact algebra
    (:func:`idapbc_cli.base.exact.exact_algebra_ok`; the float route then decides).
    """
    import sympy as sp

    from ..base.exact import exact_algebra_ok

    parts = [cm.M, cm.Md, cm.G, cm.G_perp, cm.Jg, Kv, *cm.alpha.values()]
    parts += [X for X in (cm.J2, cm.C) if X is not None]
    if any(e.free_symbols for P in parts for e in P) or any(
        getattr(v, "free_symbols", None) for v in gains.values()
    ):
        return None

    def build() -> Any:
        n = cm.M.shape[0]
        H = sp.zeros(n, n)
        for g in cm.gains:
            v = gains[g]
            H = H + (v if isinstance(v, sp.Basic) else sp.Rational(v)) * cm.alpha[g]
        return assemble(_Sympy, cm.M, cm.Md, cm.G, cm.G_perp, cm.Jg, H, Kv, J2=cm.J2, C=cm.C)

    if not exact_algebra_ok(2 * cm.M.shape[0], [*parts, *gains.values()]):
        return None
    try:
        return build()
    except (ValueError, ZeroDivisionError):
        return None
