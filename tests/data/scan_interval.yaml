# Hand-made fixture for `check --scan`: hurwitz for every k > 0, although eta is not exact
# and (8) itself needs k > 2/49.
# M = [[2, 1], [1, 1]] (M^-1 = [[1, -1], [-1, 2]]), G = e2, G_perp = e1, V = 3 (1 - cos q1),
# M_d = [[2, 1/2], [1/2, 1]] constant, so (4) holds with J2 = 0.
# (6): e1^T M_d M^-1 = (3/2, -1), so z = q1 + (3/2) q2 and alpha = [[1, 3/2], [3/2, 9/4]].
# Jg = (3, 0), D = e1 Jg; J = M M_d^-1 D with M_d^-1 = (4/7) [[1, -1/2], [-1/2, 2]]:
# J = [[18/7, 0], [6/7, 0]], beta = [[18/7, 3/7], [3/7, 0]], S_12 = -3/7 (not exact).
# det(k alpha + beta) = (9/2) k - 9/49: (8) holds for k > 2/49 (A2 and A3, rho = 9/2).
# A_cl (Kv = 1) has s^4 + (8/7) s^3 + (7k + 6)/2 s^2 + (18/7) s + 63k/8, whose Hurwitz
# determinants are 8/7, 2(14k + 3)/7, 108/49 and (108/49)(63k/8): all positive for k > 0.
name: scan_interval
description: inertially coupled pendulum with a non-exact but stabilizing design
source: tests/data (hand derivation above)
coordinates: [q1, q2]
parameters:
  c: 3
M: [[2, 1], [1, 1]]
V: "c*(1 - cos(q1))"
G: [[0], [1]]
G_perp: [[1, 0]]
Md: [[2, "1/2"], ["1/2", 1]]
invariants:
  - {expr: "q1 + 3/2*q2", gain: k}
equilibrium: {q1: 0, q2: 0}
