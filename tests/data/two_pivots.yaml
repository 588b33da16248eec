# Method 2 with n - m = 2: M = I, G = e3, G_perp = [[1, 0, 0], [0, 1, 0]], so Gamma = G_perp M_d
# has the rows X1 = (2, 0, sin q1) and X2 = (0, 2, q2).  With the pivots P = (q1, q2),
# c = -Gamma_P^-1 Gamma_F = -(sin(q1)/2, q2/2): each entry depends on its own pivot only, so
# z = q3 - integral sin(q1)/2 dq1 - integral q2/2 dq2 = q3 + cos(q1)/2 - q2^2/4,
# grad z = (-sin(q1)/2, -q2/2, 1): X1 . grad z = -sin q1 + sin q1 = 0, X2 . grad z = -q2 + q2 = 0.
# M_d(0) = diag(2, 2, 2) > 0; G_perp grad V = (-sin q1, -sin q2) = 0 at q_d = 0.
name: two_pivots
description: toy with two unactuated directions whose invariant follows by reduction to one coordinate each
source: tests/data (hand derivation)
coordinates: [q1, q2, q3]
M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
V: "cos(q1) + cos(q2)"
G: [[0], [0], [1]]
G_perp: [[1, 0, 0], [0, 1, 0]]
Md: [[2, 0, "sin(q1)"], [0, 2, "q2"], ["sin(q1)", "q2", 2]]
equilibrium: {q1: 0, q2: 0, q3: 0}
