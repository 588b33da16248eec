# A hand-built n = 4, m = 2 design (n - m = 2) for which the exactness correction exists.
# Two actuated carts q1, q2, each spring-coupled to an inverted pendulum q3, q4 (unactuated),
# and the pendulums coupled to each other: V = s (q1 q3 + q2 q4) + q3 q4 + cos(q3) + cos(q4) - 2,
# M = I, G = [e1, e2], G_perp = [e3; e4]. G_perp grad V = (s q1 + q4 - sin q3, s q2 + q3 - sin q4)
# vanishes at 0, and Jg = [[s, 0, -1, 1], [0, s, 1, -1]].
# M_d = [[2 I, B], [B, 2 I]] with B = [[1, b], [b, 1]] symmetric (b = -1/3: M_d > 0, since
# 2 I - B^2/2 > 0), constant, so (4) holds with J2 = 0.
# X = Jg M^-1 M_d G_perp^T = s B + 2 [[-1, 1], [1, -1]] = [[s - 2, s b + 2], [s b + 2, s - 2]]
#   = [[8, -4/3], [-4/3, 8]]: symmetric, so a C with J_C symmetric exists (docs/method.md), and
# positive definite, so Finsler's test passes (a full set of invariants).
# J = M M_d^-1 D is not symmetric, so the paper's law is not exact (eta-not-exact).
# Invariants: G_perp M_d M^-1 = [[1, b, 2, 0], [b, 1, 0, 2]], whose null space is spanned by
# (2, 0, -1, -b) and (0, 2, -b, -1): z1 = 2 q1 - q3 - b q4, z2 = 2 q2 - b q3 - q4.
# With b = 0 instead, X is still symmetric; with s b + 2 = +-(s - 2) it is singular.
name: coupled_4dof_corrected
description: two actuated carts spring-coupled to two coupled inverted pendulums, a correction exists (test fixture)
source: tests/data (hand derivation in the comments; figures in tests/test_corrected_4dof.py)
coordinates: [q1, q2, q3, q4]
parameters:
  s: 10       # cart-pendulum spring
  b: "-1/3"   # coupling in M_d; M_d > 0 for |b| < 1
M: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
V: "s*q1*q3 + s*q2*q4 + q3*q4 + cos(q3) + cos(q4) - 2"
G: [[1, 0], [0, 1], [0, 0], [0, 0]]
G_perp: [[0, 0, 1, 0], [0, 0, 0, 1]]
Md: [[2, 0, 1, "b"], [0, 2, "b", 1], [1, "b", 2, 0], ["b", 1, 0, 2]]
invariants:
  - {expr: "2*q1 - q3 - b*q4", gain: k1}
  - {expr: "2*q2 - b*q3 - q4", gain: k2}
equilibrium: {q1: 0, q2: 0, q3: 0, q4: 0}
Kv: [[10, 0], [0, 10]]
gains: {k1: 5, k2: 5}
