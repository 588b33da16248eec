# A design for which (6) has no solution at all near q_d: the distribution spanned by the rows
# of Gamma is not involutive (Frobenius).  M = I, G = e3, G_perp = [[1, 0, 0], [0, 1, 0]], so
# Gamma = G_perp M_d has the rows X1 = (2, 0, q2) and X2 = (0, 2, 0).
# Their Lie bracket is [X1, X2] = DX2 X1 - DX1 X2 = 0 - (0, 0, 2) = (0, 0, -2), which is not in
# span(X1, X2) at q_d = 0 (both have a zero third entry there): rank 3 = n, so no nonconstant z
# with X1 z = X2 z = 0 exists near q_d, and m = 1 was asked for.
# M_d(0) = 2 I > 0; G_perp grad V = (-sin q1, -sin q2) = 0 at q_d = 0.
name: not_involutive
description: toy whose distribution of (6) is not involutive (Heisenberg-like brackets)
source: tests/data (hand derivation)
coordinates: [q1, q2, q3]
M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
V: "cos(q1) + cos(q2)"
G: [[0], [0], [1]]
G_perp: [[1, 0, 0], [0, 1, 0]]
Md: [[2, 0, "q2"], [0, 2, 0], ["q2", 0, 2]]
equilibrium: {q1: 0, q2: 0, q3: 0}
