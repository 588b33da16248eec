name: vtol
description: >
  Planar VTOL aircraft (PVTOL) in the "modified dynamics" of acosta2005 as printed by
  Harandi & Taghirad Sec. IV.E: M = I3, V = (g/eps) cos q3,
  G = [[1, 0], [0, 1], [cos(q3)/eps, sin(q3)/eps]], q = (x, y, theta). (The range of this G
  equals that of the physical input matrix, and V differs from g y by a matched term:
  G_perp grad V = g sin q3 for both.)
  The paper's printed M_d^-1 with its printed invariants does NOT satisfy (6), and a
  diagonal M_d is infeasible (Finsler scalar -g eps m33 < 0). Here: constant
  M_d = [[m11, 0, m13], [0, m22, 0], [m13, 0, m33]] with m13 > eps m33, so (4) holds with
  J2 = 0 (M = I, M_d constant), and the two invariants are the characteristics of
  v(q3) = M_d G_perp^T = (m11 cos q3 - eps m13, m22 sin q3, m13 cos q3 - eps m33):
  z1 = q1 - (m11/m13) q3 - eps (m11 m33/m13 - m13)/sq log((m13 - eps m33 cos q3 + sq sin q3)/(m13 cos q3 - eps m33)),
  z2 = q2 + (m22/m13) log((m13 cos q3 - eps m33)/(m13 - eps m33)), sq = sqrt(m13^2 - eps^2 m33^2).
  (6) holds identically for |q3| < acos(eps m33/m13) = acos(3/5) (where v3 > 0).
  Feasibility (n - m = 1, full set of invariants): sym(Jg M^-1 M_d G_perp^T) = g (m13 - eps m33) = g/2 > 0.
source: >
  Harandi & Taghirad Sec. IV.E (model as printed, from acosta2005interconnection). M_d, the
  invariants and all numbers are ours (see systems/DERIVATIONS.md).
coordinates: [q1, q2, q3]
units:   # normalised ("modified dynamics", M = I3): only the angle has a unit
  coordinates: {q3: rad}
  note: "normalised PVTOL model (M = I3): q1, q2 are the model's normalised positions; the file states no unit of time or of the inputs"
parameters:
  eps: "1/2"     # not printed: illustrative coupling coefficient epsilon
  g: "981/100"   # not printed: gravity 9.81, exact
  m11: 2         # not printed: design constant; m11 m33 > m13^2 (M_d > 0)
  m13: "5/4"     # not printed: design constant; m13 > eps m33 makes a gain exist
  m22: 1         # not printed: design constant > 0
  m33: "3/2"     # not printed: design constant > 0
  sq: "sqrt(m13**2 - eps**2*m33**2)"   # derived (= 1)
M: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
V: "g/eps*cos(q3)"
G: [[1, 0], [0, 1], ["cos(q3)/eps", "sin(q3)/eps"]]
G_perp: [["cos(q3)", "sin(q3)", "-eps"]]
Md: [["m11", 0, "m13"], [0, "m22", 0], ["m13", 0, "m33"]]
invariants:
  - {expr: "q1 - (m11/m13)*q3 - eps*(m11*m33/m13 - m13)/sq*log((m13 - eps*m33*cos(q3) + sq*sin(q3))/(m13*cos(q3) - eps*m33))", gain: k1}
  - {expr: "q2 + (m22/m13)*log((m13*cos(q3) - eps*m33)/(m13 - eps*m33))", gain: k2}
equilibrium: {q1: 0, q2: 0, q3: 0}
gains: {k1: 10, k2: 10}   # not in the paper: illustrative; (8) needs k1 > 567018/330625 (= 1.715) and k2 > 0
claim: {verdict: pass, text: "IV.E: the LMI (8) 'can be solved easily', so q_d is stable"}
