name: pendubot
description: >
  Pendubot: 2R arm in a vertical plane, only the shoulder (q1) actuated; q1 absolute
  angle of link 1 from the upward vertical, q2 relative elbow angle; q = (0, 0) upright.
  Design of Harandi & Taghirad Sec. IV.C (method of harandi2021matching):
  M_d^-1 = [[a1, b1], [b1, X(q2)]] with a1 c1 + a1 c2 + b1 c2 = 0 (so delta3 = 0), and
  X(q2) = (b1^2 + lam e^{a(q2)})/a1 re-derived from the kinetic PDE (4), which for this
  structure is a linear first-order ODE in a1 X - b1^2 once J2 = [[0, j], [-j, 0]],
  j = w1(q2) p1 + w2(q2) p2, absorbs the p1^2 and p1 p2 terms; (4) has NO solution with
  J2 = 0 (it would need d(M^-1)_11/dq2 = 0). The paper's printed a(q2) is garbled.
  Invariant re-derived by characteristics:
  z = q1 - (delta1/delta4) log(sec q2 + tan q2) - (delta2/delta4) q2.
  (4) and (6) hold identically on |q2| < pi/2 (cos q2 > 0; at q2 = +-pi/2 the second
  component of G_perp M_d M^-1 vanishes and both z and X are singular).
  Expected (paper, reproduced exactly with g = 10, X(0) = 27): alpha = [[1, 5/9], [5/9, 25/81]],
  beta = [[-550, -420], [-420, -290]], case A1, rho = 560/81 = 6.91, k > 16900*81/560 = 2444.46.
  Gains are left out on purpose (the tool probes them).
source: >
  Harandi & Taghirad Sec. IV.C: model (16) with G = [1, 0]^T, numeric example
  c1 = 4, c2 = 1, c3 = 1.5, c5 = 2 (from harandi2021matching), M_d^-1 structure, delta_i and
  the printed alpha/beta. X(q2), J2, the invariant, c4, g, a1, X(0) are derived or chosen here
  (see systems/DERIVATIONS.md).
coordinates: [q1, q2]
units:   # angles; the file gives the paper's numbers c1..c5, g without units, so no time or torque unit
  coordinates: {q1: rad, q2: rad}
  note: "q1, q2 are angles; the file states no unit of time or of the torque u (c1..c5 and g are the paper's numbers, g = 10)"
parameters:
  c1: 4
  c2: 1
  c3: "3/2"
  c4: 5          # not printed in the paper: illustrative; c4 does not enter (6), (8) or alpha/beta at q_d
  c5: 2
  g: 10          # not printed: g = 10 is the value that reproduces the paper's beta with X(0) = 27
  a1: 1          # not printed: free design constant, a1 > 0; reproduces the paper's alpha/beta
  b1: "-(c1 + c2)*a1/c2"           # paper's constraint a1 c1 + a1 c2 + b1 c2 = 0 (b1 = -5)
  X0: 27         # not printed: (M_d^-1)_22 at q_d; 27 reproduces the paper's beta; needs a1*X0 > b1**2
  lam: "a1*X0 - b1**2"             # free constant of the ODE solution (paper's lambda e^{a(0)}); = det M_d^-1(q_d) = 2
  s: "sqrt(c1*c2)"                 # derived: sqrt(c1 c2) = 2 (s > c3 since M > 0)
  eu: "2*c1/(c1 - c2)"             # derived exponent of cos(q2) in e^{a(q2)}: 8/3
  em: "s*(s - c2)/(c2*(s + c2))"   # derived exponent of (s - c3 cos q2): 2/3
  ep: "-s*(s + c2)/(c2*(s - c2))"  # derived exponent of (s + c3 cos q2): -6
  delta1: "-b1*c2 - a1*c2"         # paper's delta1 = 4
  delta2: "-a1*c3"                 # paper's delta2 = -3/2
  delta4: "b1*c3 + 2*a1*c3"        # paper's delta4 = -9/2 (delta3 = b1 c2 + a1 c1 + a1 c2 = 0)
M:
  - ["c1 + c2 + 2*c3*cos(q2)", "c2 + c3*cos(q2)"]
  - ["c2 + c3*cos(q2)", "c2"]
V: "c4*g*cos(q1) + c5*g*cos(q1 + q2)"
G: [[1], [0]]
G_perp: [[0, 1]]
Md_inv:
  - ["a1", "b1"]
  - ["b1", "(b1**2 + lam*cos(q2)**eu*((s - c3*cos(q2))/(s - c3))**em*((s + c3*cos(q2))/(s + c3))**ep)/a1"]
invariants:
  - {expr: "q1 - (delta1/delta4)*log(sec(q2) + tan(q2)) - (delta2/delta4)*q2", gain: k}
equilibrium: {q1: 0, q2: 0}
# J2 = [[0, j], [-j, 0]], j = w1 p1 + w2 p2, solves the p1^2 and p1 p2 parts of (4); it does not
# depend on X(q2) and does not enter (6), (8) or the linearization at q_d.
J2:
  - - 0
    - "-c2*c3**2*sin(q2)*cos(q2)/(a1*(c1*c2 - c3**2*cos(q2)**2)**2)*p1 + c3*(a1*c1*c2 + 2*a1*c2*c3*cos(q2) + a1*c3**2*cos(q2)**2 + b1*c2*c3*cos(q2))*sin(q2)/(a1**2*(c1*c2 - c3**2*cos(q2)**2)**2)*p2"
  - - "c2*c3**2*sin(q2)*cos(q2)/(a1*(c1*c2 - c3**2*cos(q2)**2)**2)*p1 - c3*(a1*c1*c2 + 2*a1*c2*c3*cos(q2) + a1*c3**2*cos(q2)**2 + b1*c2*c3*cos(q2))*sin(q2)/(a1**2*(c1*c2 - c3**2*cos(q2)**2)**2)*p2"
    - 0
# Paper's figures for this example: case A1, rho = 6.91, k > 2444.46
# (exactly: rho = 560/81, k > 16900/(560/81) = 68445/28; see DERIVATIONS.md).
claim: {verdict: pass, case: A1, text: "IV.C: case A1, rho = 6.91; k from (15) stabilises q_d"}
