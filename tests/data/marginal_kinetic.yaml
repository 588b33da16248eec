# Hand-made fixture (issue 18, "a marginal corrected loop passes without (4) shown"):
# eta exact, the loop marginal, and the kinetic PDE (4) not shown to hold.
# M = I, G = e2 (q2 actuated), G_perp = e1, V = 2 q1^2, M_d = diag(1 + q1^2, 1), no J2.
# (6): G_perp M_d M^-1 grad z = (1 + q1^2) dz/dq1 = 0, so z = q2 and alpha = e2 e2^T.
# Jg = grad(dV/dq1) = (4, 0), D = e1 Jg = diag(4, 0), M_d(q_d) = I: J = D is symmetric, so
# eta is exact, C = 0 (min-norm) and beta = beta_C = diag(4, 0): every k > 0 satisfies (8).
# A_cl is block diagonal: q1'' = -4 q1 (undamped, +-2i) and q2'' = -k q2 - q2': marginal.
# (4) with J2 = 0: G_perp M_d grad_q(p^T M_d^-1 p) has d/dq1 (p1^2 / (1 + q1^2)) != 0, so the
# check kinetic_pde warns: Theorem 1's Lyapunov function is not shown to exist.
name: marginal_kinetic
description: exact eta, marginal loop, kinetic PDE (4) not satisfied by J2 = 0
source: tests/data (hand derivation above)
coordinates: [q1, q2]
M: [[1, 0], [0, 1]]
V: "2*q1**2"
G: [[0], [1]]
G_perp: [[1, 0]]
Md: [["1 + q1**2", 0], [0, 1]]
invariants:
  - {expr: "q2", gain: k}
equilibrium: {q1: 0, q2: 0}
