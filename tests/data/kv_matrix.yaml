# Copy of shared_gain.yaml (see there for alpha, beta and the bound k > 313/144) with a
# non-identity Kv given through a parameter, so that sweeps can vary it.
# Hand-made fixture: two invariants share the gain k, so alpha has rank 2 (n = 3, m = 2).
# M = I, G = [e1, e2], G_perp = e3, M_d = [[2, 0, 1], [0, 2, 1], [1, 1, 2]] (leading minors
# 2, 4, 4 > 0), constant, so (4) holds with J2 = 0. Gamma = G_perp M_d M^-1 = (1, 1, 2):
# z1 = q1 - q2 and z2 = 2 q1 - q3 solve (6), and
# alpha = (1, -1, 0)(1, -1, 0)^T + (2, 0, -1)(2, 0, -1)^T = [[5, -1, -2], [-1, 1, 0], [-2, 0, 1]],
# with null space span(1, 1, 2) = Gamma^T (a full set of invariants).
# V = q1 q3 + 2 q2 q3 + 3/2 q3^2: G_perp grad V = q1 + 2 q2 + 3 q3, so Jg = (1, 2, 3), D = e3 Jg.
# M_d^-1 e3 = (-1/2, -1/2, 1), so J = (-1/2, -1/2, 1)^T (1, 2, 3) and
# beta = [[-1/2, -3/4, -1/4], [-3/4, -1, 1/4], [-1/4, 1/4, 3]].
# Finsler: v = (1, 1, 2), v^T beta v = (v . M_d^-1 e3)(Jg . v) = 1 * 9 = 9 > 0 (= Jg M_d e3).
# det(k alpha + beta) = 9 k^2 - (313/16) k: det beta = 0 (beta = sym(u Jg) has rank 2), and the
# k^2 coefficient is v^T beta v pdet(alpha) / |v|^2 = 9 * 6 / 6 (pdet = sum of the principal
# 2x2 minors of alpha = 4 + 1 + 1). The bound is its larger root, k* = 313/144 ~ 2.17361.
name: kv_matrix
description: the shared-gain design with a full, non-identity damping matrix Kv
source: tests/data (hand derivation above)
coordinates: [q1, q2, q3]
M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
V: "q1*q3 + 2*q2*q3 + 3/2*q3**2"
G: [[1, 0], [0, 1], [0, 0]]
G_perp: [[0, 0, 1]]
Md: [[2, 0, 1], [0, 2, 1], [1, 1, 2]]
invariants:
  - {expr: "q1 - q2", gain: k}
  - {expr: "2*q1 - q3", gain: k}
parameters:
  kv: 2
# Kv > 0 for kv > 1/4; it enters only A_cl's damping block -G Kv G^T M_d^-1.
Kv: [["kv", "1/2"], ["1/2", 1]]
equilibrium: {q1: 0, q2: 0, q3: 0}
