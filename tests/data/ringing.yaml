# A hand-made design that passes but rings: the low-damping warning (tests/test_performance.py).
# M = [[2, 1], [1, 1]] (M^-1 = [[1, -1], [-1, 2]]), G = e1, G_perp = [0, 1], V = 5 q2^2 (v = 10),
# M_d = [[4, 1], [1, 2]] (M_d^-1 = [[2, -1], [-1, 4]]/7).  (6): G_perp M_d M^-1 = [-1, 3], so
# z = 3 q1 + q2 (grad z = w = (3, 1)).  At q_d = 0, D = [[0, 0], [0, v]], H = k w w^T and
# A_cl = [[0, M^-1], [-(M_d M^-1 H + D), -G Kv G^T M_d^-1]] has, by expanding det(s I - A_cl)
# (M_d M^-1 = [[3, -2], [-1, 3]]), the characteristic polynomial
#     s^4 + (2 Kv/7) s^3 + (14 k + 2 v) s^2 + (3 Kv v/7) s + 21 k v.
# The open loop [[0, M^-1], [-D, 0]] has s^4 + 2 v s^2: eigenvalues 0, 0, +-i sqrt(20), so the
# plant's time scale is 1/sqrt(20) = 0.2236 s (100 of them: 22.36 s).
# At k = 1, Kv = 1: s^4 + (2/7) s^3 + 34 s^2 + (30/7) s + 210, whose roots give sigma = 0.0554,
# time constant 18.05 s (< 22.36 s: no slow-decay) and zeta_min = 0.0172 (< 0.05: low-damping).
# Condition (8): det(k alpha + beta) = 30 k - 100/49 > 0 for k > 10/147, but J is not
# symmetric (eta-not-exact), so the (hurwitz) linearization decides: pass.
# K by hand: K_q = e1^T (M_d M^-1 H - P) = k (21, 7) (P = D has a zero first row),
# K_p = Kv e1^T M_d^-1 = Kv (2, -1)/7, K_p M = Kv (3, 1)/7.
name: ringing
description: two coupled masses, the first one actuated, little damping injected
source: tests/data (hand derivation)
coordinates: [q1, q2]
M: [[2, 1], [1, 1]]
V: "5*q2**2"
G: [[1], [0]]
G_perp: [[0, 1]]
Md: [[4, 1], [1, 2]]
invariants:
  - {expr: "3*q1 + q2", gain: k}
equilibrium: {q1: 0, q2: 0}
gains: {k: 1}
Kv: [[1]]
