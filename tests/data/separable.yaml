# Method 3 with n = 2: M = I, G = e2, G_perp = [1, 0], so Gamma = G_perp M_d = [2, q1*q2].
# - method 1: null(Gamma(0)) = span((0, 1)), and Gamma(q) (0, 1) = q1*q2 is not 0;
# - method 2: Gamma_2/Gamma_1 = q1*q2/2 depends on both coordinates (Gamma_2(0) = 0 rules out j = 2);
# - method 3: dq2/dq1 = q1*q2/2 is separable, q2 = C exp(q1^2/4), so z = q2 exp(-q1^2/4):
#   Gamma . grad z = 2 (-q1/2) q2 exp(-q1^2/4) + q1 q2 exp(-q1^2/4) = 0, grad z(0) = (0, 1).
# M_d(0) = 2 I > 0; G_perp grad V = -sin(q1) = 0 at q_d = 0.
name: separable
description: toy whose characteristic ODE dq2/dq1 = q1 q2/2 is separable
source: tests/data (hand derivation)
coordinates: [q1, q2]
M: [[1, 0], [0, 1]]
V: "cos(q1)"
G: [[0], [1]]
G_perp: [[1, 0]]
Md: [[2, "q1*q2"], ["q1*q2", 2]]
equilibrium: {q1: 0, q2: 0}
