# Hand-made fixture: condition (8) holds, eta is not exact, the linearization is marginal.
# M = M_d = I, G = e2 (q2 actuated), G_perp = e1, V = 2 q1^2 + 2 q1 q2.
# (6): G_perp M_d M^-1 grad z = dz/dq1 = 0, so z = q2 and alpha = e2 e2^T (alpha_1 = 0).
# Jg = grad(dV/dq1) = (4, 2), D = e1 Jg = [[4, 2], [0, 0]] = J: S = [[0, 1], [-1, 0]].
# beta = [[4, 1], [1, 0]]; det(k alpha + beta) = 4k - 1: k > 1/4 (cases A2 and A3, rho = 4).
# A_cl is block triangular: q2'' = -k q2 - q2' (damped), q1'' = -4 q1 - 2 q2 (undamped):
# eigenvalues +-2i and the roots of s^2 + s + k. Marginal, with eta not exact: inconclusive.
name: marginal_not_exact
description: undamped unactuated oscillator driven by the actuated coordinate
source: tests/data (hand derivation above)
coordinates: [q1, q2]
M: [[1, 0], [0, 1]]
V: "2*q1**2 + 2*q1*q2"
G: [[0], [1]]
G_perp: [[1, 0]]
Md: [[1, 0], [0, 1]]
invariants:
  - {expr: "q2", gain: k}
equilibrium: {q1: 0, q2: 0}
