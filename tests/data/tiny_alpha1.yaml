# alpha_1 = (dz/dq1)^2 = e^2/1e10 is zero relative to alpha's scale (alpha_3 = 1e10) but not
# in absolute terms: check and sweep must agree that it is zero (warning
# alpha-diagonal-zero, the -beta1/alpha1 term of (15) dropped).  e = exp(1) makes the input
# inexact, so the tolerance applies.  M = diag(1, m2), G = e1, G_perp = [0, 1]:
# (6) reads b dz/dq1 + (c/m2) dz/dq2 = 0 with Md = [[a, b], [b, c]], solved by
# z = s ((c/m2) q1 - b q2); with b = -1, c = 1, m2 = 1e10/e, s = 1e5 that is
# z = e/1e5 q1 + 1e5 q2.
name: tiny_alpha1
coordinates: [q1, q2]
parameters:
  g: 10
  m2: "10**10/exp(1)"
M: [[1, 0], [0, "m2"]]
V: "g*cos(q2)"
G: [[1], [0]]
Md: [[2, -1], [-1, 1]]
invariants:
  - {expr: "exp(1)/10**5*q1 + 10**5*q2", gain: k}
equilibrium: {q1: 0, q2: 0}
