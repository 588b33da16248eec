# Hand-made fixture (issue 23, "A constant J2 is dropped from the linearization"): n = 3, m = 2,
# a constant J2 that does not vanish at (q_d, p = 0).
# M = I, G = [e1, e2], G_perp = e3, constant M_d = [[3, -3, 0], [-3, 10, -4], [0, -4, 5]]
# (leading minors 3, 21, 57 > 0). J2 = 5 [[0, -1, 0], [1, 0, 0], [0, 0, 0]] is skew and
# G_perp J2 = 0, so (4) holds with it (M, M_d constant: (4) is G_perp 2 J2 M_d^-1 p = 0).
# Gamma = G_perp M_d M^-1 = (0, -4, 5): z1 = 5 q2 + 4 q3 and z2 = q1 solve (6).
# V = 2 q1 q3 - 3 q2 q3 - q3^2/2: G_perp grad V = 2 q1 - 3 q2 - q3 vanishes at q_d = 0, Jg = (2, -3, -1).
# The law's term G (G^T G)^-1 G^T J2 M_d^-1 p = J2 M_d^-1 p is linear in p: it belongs in A_cl.
# Without it the loop at the probe is hurwitz; with it it is unstable (tests/test_closed_loop.py
# derives both from finite differences of the plant and the exported law).
name: constant_j2
description: a constant gyroscopic J2 that destabilises a loop whose eta is not exact
source: tests/data (hand derivation above)
coordinates: [q1, q2, q3]
M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
V: "2*q1*q3 - 3*q2*q3 - q3**2/2"
G: [[1, 0], [0, 1], [0, 0]]
G_perp: [[0, 0, 1]]
Md: [[3, -3, 0], [-3, 10, -4], [0, -4, 5]]
J2: [[0, -5, 0], [5, 0, 0], [0, 0, 0]]
invariants:
  - {expr: "5*q2 + 4*q3", gain: k}
  - {expr: "q1", gain: k}
equilibrium: {q1: 0, q2: 0, q3: 0}
