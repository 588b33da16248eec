name: cart_pole
description: >
  Cart-pole (inverted pendulum on a cart), normalised model of acosta2005: q1 = theta,
  pendulum angle from the upward vertical, q2 = x, cart position; only the cart is
  actuated; q = (0, 0) upright (maximum of V = c cos q1).
  Design of Harandi & Taghirad Sec. IV.D (method of harandi2021matching):
  M_d^-1 = [[X(q1), b1], [b1, a1]], X(q1) = (b1^2 + lam e^{a(q1)})/a1 re-derived from the
  kinetic PDE (4) with J2 = [[0, j], [-j, 0]], j = w1(q1) p1 + w2(q1) p2 (no solution with
  J2 = 0: it would need d(M^-1)_22/dq1 = 0). The printed a(q) has typos; here
  e^{a(q1)} = (m3 - b^2)/(m3 - b^2 cos^2 q1) exp(2 b1/(a1 sqrt(m3)) (atanh(b cos q1/sqrt(m3)) - atanh(b/sqrt(m3)))),
  smooth and positive for all q1, so M_d^-1 > 0 everywhere (a1 > 0, lam > 0).
  Invariant by characteristics (equals minus the paper's printed V_dh argument):
  z = q2 + (a1/b1) q1 + (b1^2 - a1^2 m3)/(b1 sq) log((b b1 + a1 m3 cos q1 + sq sin q1)/(a1 m3 + b b1 cos q1)),
  sq = sqrt(b^2 b1^2 - a1^2 m3^2). (6) holds identically for |q1| < acos(-a1 m3/(b b1))
  = acos(4/5) (where a1 m3 + b b1 cos q1 < 0); (4) holds identically for all q1.
  A gain exists iff a1 m3 + b b1 < 0. Here alpha = [[4, 2], [2, 1]],
  beta = c [[-81, -21], [-21, 0]] with c = g/l = 981/50: beta_3 = 0 (the paper prints
  beta_3 = -b c X(0) - b1 m3 c, which is J21, and beta_2 = (beta_1 + beta_3)/2, both wrong).
source: >
  Harandi & Taghirad Sec. IV.D (model from acosta2005interconnection, M_d^-1 structure);
  X(q1), J2, the invariant and all numbers are derived or chosen here (see systems/DERIVATIONS.md).
coordinates: [q1, q2]
units:   # l in m and the masses in kg (parameters): the model is the physical one divided by m_p l^2
  coordinates: {q1: rad, q2: m}
  time: s
  inputs: ["1/(m*s^2)"]
  note: "normalised model (acosta2005): the equations of motion are divided by m_p l^2 = 1/4 kg*m^2, so u is the cart force F in N divided by m_p l^2 (F = u/4 N)"
parameters:
  l: "1/2"       # not printed: illustrative pendulum length (m)
  m_p: 1         # not printed: illustrative pendulum mass (kg), the paper's m
  M_c: 3         # not printed: illustrative cart mass (kg), the paper's M; (m + M)/m = 4 makes sqrt(m3) rational
  g: "981/100"   # not printed: gravity 9.81, exact
  b: "1/l"                          # paper: b = 1/l (= 2)
  m3: "(m_p + M_c)/(m_p*l**2)"      # paper: m3 = (m + M)/(m l^2) (= 16)
  c: "g/l"                          # paper: c = g/l (= 981/50)
  a1: 1          # not printed: free design constant, a1 > 0
  b1: -10        # not printed: free design constant; needs a1 m3 + b b1 < 0 (b1 < -8) for a gain to exist; b1^2 - 64 = 36 keeps sq rational
  X0: 101        # not printed: (M_d^-1)_11 at q_d; needs a1 X0 > b1^2 (M_d > 0)
  lam: "a1*X0 - b1**2"              # free constant of the ODE solution (paper's lambda e^{a(0)}) = det M_d^-1(q_d) = 1
  sq: "sqrt(b**2*b1**2 - a1**2*m3**2)"   # derived (= 12); real because |b b1| > a1 m3
M: [["1", "b*cos(q1)"], ["b*cos(q1)", "m3"]]
V: "c*cos(q1)"
G: [[0], [1]]
G_perp: [[1, 0]]
Md_inv:
  - ["(b1**2 + lam*(m3 - b**2)/(m3 - b**2*cos(q1)**2)*exp(2*b1/(a1*sqrt(m3))*(atanh(b*cos(q1)/sqrt(m3)) - atanh(b/sqrt(m3)))))/a1", "b1"]
  - ["b1", "a1"]
invariants:
  - {expr: "q2 + (a1/b1)*q1 + (b1**2 - a1**2*m3)/(b1*sq)*log((b*b1 + a1*m3*cos(q1) + sq*sin(q1))/(a1*m3 + b*b1*cos(q1)))", gain: k}
equilibrium: {q1: 0, q2: 0}
# J2 = [[0, j], [-j, 0]], j = w1 p1 + w2 p2, solves the p2^2 and p1 p2 parts of (4); it does not
# depend on X(q1) and does not enter (6), (8) or the linearization at q_d.
J2:
  - - 0
    - "-b*sin(q1)*(a1*b**2*cos(q1)**2 + a1*m3 + b*b1*cos(q1))/(a1**2*(m3 - b**2*cos(q1)**2)**2)*p1 + b**2*sin(q1)*cos(q1)/(a1*(m3 - b**2*cos(q1)**2)**2)*p2"
  - - "b*sin(q1)*(a1*b**2*cos(q1)**2 + a1*m3 + b*b1*cos(q1))/(a1**2*(m3 - b**2*cos(q1)**2)**2)*p1 - b**2*sin(q1)*cos(q1)/(a1*(m3 - b**2*cos(q1)**2)**2)*p2"
    - 0
claim: {verdict: pass, case: A1, text: "IV.D: case A1; k from (15) stabilises q_d"}
