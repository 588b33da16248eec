# Hand-made fixture: n - m = 2 with G_perp rows that are not orthogonal (for t != 0).
# M = M_d = I, G = e1, G_perp = [[0, 1, 0], [0, t, 1]] (G_perp G = 0, rank 2 for every t),
# V = 2 q1 q2 + 3/2 q2^2 + q2 q3 + q3^2, whose Hessian is K = [[0, 2, 0], [2, 3, 1], [0, 1, 2]].
# (6): G_perp grad z = 0 means dz/dq2 = dz/dq3 = 0, so z = q1 and alpha = e1 e1^T.
# Projector (MATH.md): P_perp = G_perp^T (G_perp G_perp^T)^-1 G_perp = diag(0, 1, 1) for
# every t, so D = J = P_perp K = [[0, 0, 0], [2, 3, 1], [0, 1, 2]],
# beta = [[0, 1, 0], [1, 3, 1], [0, 1, 2]], det(k alpha + beta) = 5k - 2: k > 2/5.
# The paper's row sum Q = sum_i r_i r_i^T / |r_i|^2 is diag(0, 1, 1) only for t = 0; for
# t = 1 it is [[0, 0, 0], [0, 3/2, 1/2], [0, 1/2, 1/2]], which gives
# D = Q K = [[0, 0, 0], [3, 5, 5/2], [1, 2, 3/2]], beta = [[0, 3/2, 1/2], [3/2, 5, 9/4], [1/2, 9/4, 3/2]]
# and det(k alpha + beta) = (39/16) k - 5/4: k > 20/39. The tool must say 2/5.
name: nonorthogonal_gperp
description: two unactuated directions whose annihilator rows are not orthogonal
source: tests/data (hand derivation above)
coordinates: [q1, q2, q3]
parameters:
  t: 1
M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
V: "2*q1*q2 + 3/2*q2**2 + q2*q3 + q3**2"
G: [[1], [0], [0]]
G_perp: [[0, 1, 0], [0, "t", 1]]
Md: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
invariants:
  - {expr: "q1", gain: k}
equilibrium: {q1: 0, q2: 0, q3: 0}
