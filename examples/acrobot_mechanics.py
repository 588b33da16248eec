"""The Acrobot of Harandi & Taghirad IV.B, derived with sympy.physics.mechanics and checked via the API.

Run it with ``python examples/acrobot_mechanics.py``.  It builds the two-link arm
with ``LagrangesMethod`` (q1 the absolute angle of link 1 from the upward
vertical, q2 the relative elbow angle, only the elbow actuated), hands the mass
matrix and the potential to ``System.from_sympy`` together with the design of
IV.B (constant M_d, V_dh = k/2 (q1 - mu q2)^2) and checks it.  The physical
numbers are the ones that give systems/acrobot.yaml's c1..c5 = 4, 1, 3/2, 3, 2:
link 1 balanced (lc1 = 0, I1 = 7/4), l1 = 3/4, m2 = 4, lc2 = 1/2, I2 = 0.
"""

from __future__ import annotations

import sympy as sp
import sympy.physics.mechanics as me

import idapbc_cli as ip


def acrobot() -> tuple[list[sp.Basic], sp.Matrix, sp.Expr, dict[sp.Symbol, sp.Expr]]:
    """Coordinates, mass matrix, potential energy and parameter values of the Acrobot."""
    q1, q2 = me.dynamicsymbols("q1 q2")
    u1, u2 = me.dynamicsymbols("q1 q2", 1)
    m1, m2, l1, lc1, lc2, I1, I2, g = sp.symbols("m1 m2 l1 lc1 lc2 I1 I2 g", positive=True)
    N = me.ReferenceFrame("N")  # x to the right, y up
    A = N.orientnew("A", "Axis", (-q1, N.z))  # link 1, q1 from the upward vertical
    B = A.orientnew("B", "Axis", (-q2, A.z))  # link 2, q2 relative to link 1
    O = me.Point("O")
    O.set_vel(N, 0)
    P1 = O.locatenew("P1", lc1 * A.y)  # centre of mass of link 1
    E = O.locatenew("E", l1 * A.y)  # elbow
    P2 = E.locatenew("P2", lc2 * B.y)  # centre of mass of link 2
    for P in (P1, E, P2):
        P.v2pt_theory(O if P is not P2 else E, N, A if P is not P2 else B)
    link1 = me.RigidBody("link1", P1, A, m1, (me.inertia(A, 0, 0, I1), P1))
    link2 = me.RigidBody("link2", P2, B, m2, (me.inertia(B, 0, 0, I2), P2))
    V = m1 * g * P1.pos_from(O).dot(N.y) + m2 * g * P2.pos_from(O).dot(N.y)
    L = me.Lagrangian(N, link1, link2) - V
    lm = me.LagrangesMethod(L, [q1, q2])
    lm.form_lagranges_equations()
    M = lm.mass_matrix.applyfunc(lambda e: sp.trigsimp(sp.expand(e)))
    values = {
        m1: sp.Integer(1), m2: sp.Integer(4), l1: sp.Rational(3, 4), lc1: sp.Integer(0),
        lc2: sp.Rational(1, 2), I1: sp.Rational(7, 4), I2: sp.Integer(0), g: sp.Rational(981, 100),
    }
    del u1, u2
    return [q1, q2], M, sp.simplify(V), values


def design() -> ip.System:
    """The IDA-PBC design of IV.B on the derived model."""
    q, M, V, values = acrobot()
    c1 = M[0, 0] - 2 * M[0, 1] + M[1, 1]  # c1 = M11 - 2 M12 + M22 (the cos q2 terms cancel)
    c2 = M[1, 1]
    c1v, c2v = sp.nsimplify(c1.xreplace(values)), sp.nsimplify(c2.xreplace(values))
    mu = -1 / (1 + sp.sqrt(c1v / c2v))  # (6) holds identically only for this mu
    a1, a3 = sp.Integer(1), sp.Integer(2)  # free design constants, M_d > 0
    a2 = mu * a1 / (1 + 2 * mu)
    return ip.System.from_sympy(
        q, M, V, sp.Matrix([[0], [1]]),
        Md=sp.Matrix([[a1, a2], [a2, a3]]),
        invariants=[(q[0] - mu * q[1], "k")],
        qd={q[0]: 0, q[1]: 0},
        params=values,
        name="acrobot (sympy.physics.mechanics)",
    )


result = ip.check(design())

if __name__ == "__main__":
    print(result)
