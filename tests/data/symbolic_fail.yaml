# Hand-made fixture for a decided fail in symbolic mode (run with --set w=null).
# M = M_d = I, G = e2, G_perp = e1, V = -2 q1^2 + 2 q1 q2 (q1 is an inverted direction).
# (6) reads dz/dq1 = 0, so z = w q2 solves it for every w: alpha = diag(0, w^2).
# Jg = (-4, 2), J = D = [[-4, 2], [0, 0]], beta = [[-4, 1], [1, 0]].
# The common null space of alpha is e1 whatever w != 0 is, and e1^T beta e1 = -4 < 0:
# Finsler says no gain exists, for every value of the free parameter w.
name: symbolic_fail
description: no gain for any value of the free invariant scale w
source: tests/data (hand derivation above)
coordinates: [q1, q2]
parameters:
  w: 2
M: [[1, 0], [0, 1]]
V: "-2*q1**2 + 2*q1*q2"
G: [[0], [1]]
G_perp: [[1, 0]]
Md: [[1, 0], [0, 1]]
invariants:
  - {expr: "w*q2", gain: k}
equilibrium: {q1: 0, q2: 0}
