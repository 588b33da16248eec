# Hand-made fixture: exactly marginal, but the float A_cl rounds to "hurwitz".
# In coordinates q: M = M_d = I, G = e1, V = q1 q2 + q2^2/6, z = q1 (gain k), Kv = 1.
# G_perp = e2, Jg = grad(dV/dq2) = (1, 1/3), D = e2 Jg, alpha = e1 e1^T,
# beta = [[0, 1/2], [1/2, 1/3]]: det(k alpha + beta) = k/3 - 1/4, so k > 3/4.
# A_cl is block triangular: q1'' = -k q1 - q1' and q2'' = -q1 - q2/3, so its
# characteristic polynomial is (s^2 + s + k)(s^2 + 1/3): +-i/sqrt(3) on the axis.
# S = [[0, 1/2], [-1/2, 0]]: eta is not exact, so the verdict is inconclusive.
# The file writes it in x with q = T x, T = [[3/5, -4/5], [4/5, 3/5]] (a rational
# rotation, so the orthogonal projection of (10) is unchanged): the float entries
# 3/5, 4/5 round, and the float A_cl has max Re = -3.9e-17 (looks hurwitz).
name: marginal_rounding
description: hand-derived, exactly marginal; rotated so that the float A_cl rounds
source: tests/data (hand derivation)
coordinates: [x1, x2]
M: [[1, 0], [0, 1]]
Md: [[1, 0], [0, 1]]
V: "1*(3/5*x1 - 4/5*x2)*(4/5*x1 + 3/5*x2) + 1/3*(4/5*x1 + 3/5*x2)**2/2"
G: [["3/5"], ["-4/5"]]
invariants:
  - {expr: "3/5*x1 - 4/5*x2", gain: k}
equilibrium: {x1: 0, x2: 0}
gains: {k: "3"}

