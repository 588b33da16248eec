name: acrobot
description: >
  Acrobot: 2R arm in a vertical plane, only the elbow (q2) actuated; q1 is the
  absolute angle of link 1 from the upward vertical, q2 the relative elbow angle,
  so q = (0, 0) is the upright position (maximum of V).
  Design of Harandi & Taghirad Sec. IV.B: constant M_d = [[a1, a2], [a2, a3]],
  V_dh = k/2 (q1 - mu q2)^2. (6) holds identically in q only for
  mu = -1/(1 + sqrt(c1/c2)) and a2 = mu a1/(1 + 2 mu); M_d > 0 iff a1 > 0 and
  a3 > a2/(1 - sqrt(c1/c2)). With constant M_d and M = M(q2), (4) holds with J2 = 0.
  A gain exists iff (c4 - sqrt(c1/c2) c5)(1 - sqrt(c1/c2)) > 0, independently of a1, a3
  (here c4 = 3 < sqrt(c1/c2) c5 = 4: feasible; c4 = 5 would make rho < 0).
source: >
  Harandi & Taghirad Sec. IV.B, model (16) from donaire2017robust, M_d structure and mu
  from d2006further (Mahindrakar, Astolfi, Ortega, Viola 2006). The numbers are ours
  (illustrative; the paper prints none for the Acrobot). See systems/DERIVATIONS.md.
coordinates: [q1, q2]
units:   # angles; the numbers are illustrative, without units
  coordinates: {q1: rad, q2: rad}
  note: "q1, q2 are angles; the file states no unit of time or of the torque u (illustrative numbers)"
parameters:
  c1: 4          # not printed for the Acrobot: illustrative, reuses the paper's Pendubot numbers (sqrt(c1/c2) = 2)
  c2: 1          # not printed for the Acrobot: illustrative (see c1)
  c3: "3/2"      # not printed for the Acrobot: illustrative (see c1); c3**2 < c1*c2 so M > 0 for all q2
  c4: 3          # not printed: illustrative; e.g. m2 = 4, l1 = 3/4, lc2 = 1/2, I2 = 0, link 1 balanced (lc1 = 0, I1 = 7/4)
  c5: 2          # not printed for the Acrobot: illustrative (see c1)
  g: "981/100"   # not printed: gravity 9.81, exact
  mu: "-1/(1 + sqrt(c1/c2))"      # paper (d2006further); needed for (6) to hold identically
  a1: 1          # not printed: free design constant, a1 > 0
  a2: "mu*a1/(1 + 2*mu)"          # required by (6) (docs/method.md); negative when c1 > c2
  a3: 2          # not printed: free design constant with a3 > a2/(1 - sqrt(c1/c2)) (= 1 here), so M_d > 0
M:
  - ["c1 + c2 + 2*c3*cos(q2)", "c2 + c3*cos(q2)"]
  - ["c2 + c3*cos(q2)", "c2"]
V: "c4*g*cos(q1) + c5*g*cos(q1 + q2)"
G: [[0], [1]]
G_perp: [[1, 0]]
Md: [["a1", "a2"], ["a2", "a3"]]
invariants:
  - {expr: "q1 - mu*q2", gain: k}
equilibrium: {q1: 0, q2: 0}
claim: {verdict: pass, case: A1, text: "IV.B: case A1; k from (15) stabilises q_d"}
