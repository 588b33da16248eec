"""Condition (8) at q_d: the matrices alpha_i, beta and the Jacobian J of grad eta.

This module owns the formulas of docs/method.md "What to compute at q_d":

* ``alpha_i = grad z_i grad z_i^T`` at q_d (the Hessian of 1/2 (z_i - z_i*)^2);
  invariants that share a gain are summed into one alpha per gain;
* ``Jg = d(G_perp grad V)/dq`` at q_d ((n-m) x n); because ``G_perp grad V``
  vanishes at an assignable q_d, derivatives of M, M_d and G_perp drop out;
* ``J = M M_d^-1 G_perp^T (G_perp G_perp^T)^-1 Jg`` (the projection P_perp, not
  the paper's row sum, which assumes orthogonal rows);
* ``beta = (J + J^T)/2`` and the skew part ``S = (J - J^T)/2``: when S is not
  zero eta is not a function and Theorem 1's proof does not apply.

Everything is exact sympy (rationals stay rationals); parameters may stay free
symbols, in which case the matrices are expressions in them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import sympy as sp

from ..base.deadline import step
from ..base.exact import MAX_CANCEL_NODES, tree_size
from ..model.system import System, with_annihilator

if TYPE_CHECKING:
    from .correction import Correction


@dataclass(frozen=True)
class ConditionMatrices:
    """The ingredients of condition (8) and of the linearization, at q_d.

    All matrices are grounded (parameters substituted, q = q_d); entries are
    exact sympy numbers, or expressions of the free parameters.
    """

    gains: tuple[str, ...]
    alpha: dict[str, sp.Matrix]
    grad_z: tuple[sp.Matrix, ...]
    beta: sp.Matrix
    skew: sp.Matrix
    J: sp.Matrix
    Jg: sp.Matrix
    D: sp.Matrix
    M: sp.Matrix
    Md: sp.Matrix
    Md_inv: sp.Matrix
    G: sp.Matrix
    G_perp: sp.Matrix
    #: ``J2(q_d, p = 0)``, the part of J2 that makes ``J2 M_d^-1 p`` linear in p and so enters
    #: A_cl (docs/method.md, "Linearized closed loop"); None when it is zero (no J2, or J2
    #: linear in p).
    J2: sp.Matrix | None = None
    #: The exactness correction C of the law ``u - C (q - q_d)`` these matrices describe (None:
    #: the paper's law).  With it, beta, J and skew are those of ``J_C = M M_d^-1 (D + G C)``
    #: (see :func:`corrected`; docs/method.md, "The exactness correction").
    C: sp.Matrix | None = None

    @property
    def exact(self) -> bool:
        """True when every entry of alpha and beta is rational."""
        ents = [*self.beta, *(e for a in self.alpha.values() for e in a)]
        return all(getattr(e, "is_Rational", False) for e in ents)

    @property
    def symbolic(self) -> bool:
        """True when free parameters remain in alpha or beta."""
        ents = [*self.beta, *(e for a in self.alpha.values() for e in a)]
        return any(e.free_symbols for e in ents)

    def skew_norm(self) -> sp.Expr:
        """Frobenius norm of the skew part S of J."""
        return sp.sqrt(sum(e**2 for e in self.skew))

    def condition_matrix(self, gains: dict[str, sp.Expr]) -> sp.Matrix:
        """``C(k) = sum_i k_i alpha_i + beta`` for the given gain values."""
        C = self.beta
        for g in self.gains:
            C = C + gains[g] * self.alpha[g]
        return sp.Matrix(C)


def _clean(e: sp.Expr) -> sp.Expr:
    """Cheap normalisation: exact numbers stay as they are, expressions are cancelled.

    An expression of more than :data:`idapbc_cli.base.exact.MAX_CANCEL_NODES` nodes stays as it is.
    """
    if e.free_symbols:
        return sp.cancel(e) if tree_size(e, MAX_CANCEL_NODES) <= MAX_CANCEL_NODES else e
    if e.is_Rational:
        return e
    # Algebraic numbers (sqrt of parameters, cos of pi/6): radsimp keeps them exact and short.
    return sp.radsimp(sp.expand(e))


def condition_matrices(system: System) -> ConditionMatrices:
    """Compute alpha_i, beta, J, S and the linearization pieces at q_d.

    Parameters
    ----------
    system
        A built system; ``G_perp`` is computed when the file has none.

    Returns
    -------
    ConditionMatrices
    """
    step("condition matrices")
    s = with_annihilator(system)
    assert s.G_perp is not None
    q = s.q
    gradV = [sp.diff(s.V, x) for x in q]
    unmatched = s.G_perp * sp.Matrix(gradV)
    Jg_sym = unmatched.jacobian(list(q))
    Jg = sp.Matrix(s.ground(Jg_sym)).applyfunc(_clean)
    Gp = sp.Matrix(s.ground(s.G_perp)).applyfunc(_clean)
    M = sp.Matrix(s.ground(s.M)).applyfunc(_clean)
    Md_inv = s.inertia_desired_inv_at_qd().applyfunc(_clean)
    Md = s.inertia_desired_at_qd().applyfunc(_clean)
    G = sp.Matrix(s.ground(s.G)).applyfunc(_clean)
    D = (Gp.T * (Gp * Gp.T).inv() * Jg).applyfunc(_clean)
    J = (M * Md_inv * D).applyfunc(_clean)
    beta = ((J + J.T) / 2).applyfunc(_clean)
    skew = ((J - J.T) / 2).applyfunc(_clean)
    J2 = None
    if s.J2 is not None:
        J2 = sp.Matrix(s.ground(s.J2)).xreplace({x: 0 for x in s.p}).applyfunc(_clean)
        if all(e == 0 for e in J2):
            J2 = None
    alpha: dict[str, sp.Matrix] = {}
    grads: list[sp.Matrix] = []
    for inv in s.invariants:
        g = sp.Matrix([sp.diff(inv.expr, x) for x in q])
        g = sp.Matrix(s.ground(g)).applyfunc(_clean)
        grads.append(g)
        a = (g * g.T).applyfunc(_clean)
        alpha[inv.gain] = (alpha[inv.gain] + a) if inv.gain in alpha else a
    return ConditionMatrices(
        gains=s.gain_names,
        alpha=alpha,
        grad_z=tuple(grads),
        beta=beta,
        skew=skew,
        J=J,
        Jg=Jg,
        D=D,
        M=M,
        Md=Md,
        Md_inv=Md_inv,
        G=G,
        G_perp=Gp,
        J2=J2,
    )


def corrected(cm: ConditionMatrices, correction: Correction) -> ConditionMatrices:
    """The condition matrices of the corrected law ``u - C (q - q_d)``.

    beta -> ``beta_C = (J_C + J_C^T)/2``, J -> ``J_C``, skew -> the skew part of
    ``J_C`` and C set, so that every decision of check (condition (8), the bounds,
    the probe, eta's exactness, A_cl with ``G C`` in its stiffness) runs unchanged
    on the corrected design, as the sweep's ``--correct`` does (docs/method.md,
    "The exactness correction").  Whether ``J_C`` is symmetric was decided once,
    by the correction (``correction.exists``): then the skew part is zero, exactly.
    """
    from dataclasses import replace

    J_C = sp.Matrix(correction.J)
    n = cm.M.shape[0]
    skew = sp.zeros(n, n) if correction.exists else (J_C - J_C.T) / 2
    return replace(cm, beta=sp.Matrix(correction.beta), J=J_C, skew=skew, C=sp.Matrix(correction.C))
