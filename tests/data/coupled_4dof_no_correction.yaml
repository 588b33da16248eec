# A hand-built n = 4, m = 2 design for which no exactness correction exists.
# Two actuated carts q1, q2, each coupled by a spring to an inverted pendulum
# q3, q4 (unactuated): V = 3 q1 q3 + 3 q2 q4 + cos(q3) + cos(q4) - 2, M = I.
# G = [e1, e2], G_perp = [e3; e4], so Jg = d(G_perp grad V)/dq at 0 is
#   [[3, 0, -1, 0], [0, 3, 0, -1]].
# M_d = [[4 I, B], [B^T, 2 I]] with B = [[1, -1], [1, 1]] (eigenvalues > 0).
# X = Jg M^-1 M_d G_perp^T = 3 B - 2 I = [[1, -3], [3, 1]] is not symmetric:
# no C makes J_C symmetric.  Its symmetric part is I > 0, so Finsler's test passes.
# Invariants: null of G_perp M_d M^-1 = [[1, 1, 2, 0], [-1, 1, 0, 2]] is spanned by
# (2, 0, -1, 1) and (0, 2, -1, -1): z1 = 2 q1 - q3 + q4, z2 = 2 q2 - q3 - q4.
# By hand, the nearest M_d with X symmetric needs B symmetric (X = 3 B - E, E
# symmetric), so the target is B = sym(B) = I, i.e. M_d = [[4 I, I], [I, 2 I]],
# at Frobenius distance 2, where X = I > 0.
name: coupled_4dof
description: two actuated carts spring-coupled to two inverted pendulums (test fixture)
source: tests/data (hand derivation in the comments)
coordinates: [q1, q2, q3, q4]
M: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
V: "3*q1*q3 + 3*q2*q4 + cos(q3) + cos(q4) - 2"
G: [[1, 0], [0, 1], [0, 0], [0, 0]]
G_perp: [[0, 0, 1, 0], [0, 0, 0, 1]]
Md: [[4, 0, 1, -1], [0, 4, 1, 1], [1, 1, 2, 0], [-1, 1, 0, 2]]
invariants:
  - {expr: "2*q1 - q3 + q4", gain: k1}
  - {expr: "2*q2 - q3 - q4", gain: k2}
equilibrium: {q1: 0, q2: 0, q3: 0, q4: 0}
