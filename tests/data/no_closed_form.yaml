# A design whose PDE (6) has no closed-form solution that methods 1-3 find (method 4).
# M = I, G = e2, G_perp = [1, 0], so Gamma = G_perp M_d = [2 + sin(q1*q2), 1]:
# - method 1: null(Gamma(0)) = span((1, -2)), and Gamma(q) (1, -2) = sin(q1*q2) is not 0;
# - method 2: Gamma_1/Gamma_2 = 2 + sin(q1*q2) depends on both coordinates;
# - method 3: dq1/dq2 = 2 + sin(q1*q2) is not solvable by sympy's dsolve (NotImplementedError
#   after about 6 s, or the time budget first).
# Gamma(0) = (2, 1) != 0, so an invariant exists near q_d (one vector field), just not in closed form.
# M_d(0) = [[2, 1], [1, 2]] > 0; G_perp grad V = -sin(q1) = 0 at q_d = 0.
name: no_closed_form
description: toy whose characteristic ODE dq1/dq2 = 2 + sin(q1 q2) has no closed form
source: tests/data (hand derivation)
coordinates: [q1, q2]
M: [[1, 0], [0, 1]]
V: "cos(q1)"
G: [[0], [1]]
G_perp: [[1, 0]]
Md: [["2 + sin(q1*q2)", 1], [1, 2]]
equilibrium: {q1: 0, q2: 0}
