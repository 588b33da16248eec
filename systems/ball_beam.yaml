name: ball_beam
description: >
  Ball and beam (normalised model of Ortega et al. 2002): q1 = r, ball position along the
  beam, q2 = beam angle; only the beam is actuated. M = diag(1, L^2 + q1^2),
  V = g q1 sin q2, G = [0, 1]^T, G_perp = [1, 0]; q_d = (r*, 0) is assignable for any r*
  (G_perp grad V = g sin q2); here r* = 0.
  Our own design (not Ortega et al.'s M_d): require G_perp M_d M^-1 to be proportional to
  the constant row [1, kap], which makes the invariant of (6) linear, z = q2 - kap q1,
  valid identically in q. With (M_d^-1)_22 = phi constant this forces
  (M_d^-1)_12 = -kap phi (L^2 + q1^2); the kinetic PDE (4), with J2 = [[0, j], [-j, 0]],
  j = w1 p1 + w2 p2 absorbing the p1^2 and p2^2 parts, leaves a linear ODE for
  (M_d^-1)_11(q1) whose solution is kap^2 phi (L^2 + q1^2)^2 + lam exp(-kap^2 q1^2).
  Then det M_d^-1 = phi lam exp(-kap^2 q1^2) > 0: M_d > 0 for all q when phi, lam > 0.
  (4) and (6) hold identically in q. A gain exists iff kap > 0 (Finsler scalar g kap phi/det).
source: >
  Model: Ortega, Spong, Gomez-Estern, Blankenstein, IEEE TAC 47(8), 2002 (ball and beam
  example, normalised). M_d, J2, invariant and numbers are ours, derived for Theorem 1 of
  Harandi & Taghirad (see systems/DERIVATIONS.md).
coordinates: [q1, q2]
units:   # normalised model: only the beam angle has a unit
  coordinates: {q2: rad}
  note: "normalised model (Ortega et al. 2002): the ball position q1 is in the unit of L; the file states no unit of time or of the input u"
parameters:
  L: 1           # not printed: illustrative beam length parameter of the normalised model
  g: "981/100"   # not printed: gravity 9.81, exact
  kap: 1         # not printed: design constant, slope of the invariant; kap > 0 for a gain to exist
  phi: 1         # not printed: design constant (M_d^-1)_22 > 0
  lam: 1         # not printed: free constant of the ODE solution, lam > 0 (= det M_d^-1 at q1 = 0)
M: [[1, 0], [0, "L**2 + q1**2"]]
V: "g*q1*sin(q2)"
G: [[0], [1]]
G_perp: [[1, 0]]
Md_inv:
  - ["kap**2*phi*(L**2 + q1**2)**2 + lam*exp(-kap**2*q1**2)", "-kap*phi*(L**2 + q1**2)"]
  - ["-kap*phi*(L**2 + q1**2)", "phi"]
invariants:
  - {expr: "q2 - kap*q1", gain: k}
equilibrium: {q1: 0, q2: 0}   # r* = 0; any r* is assignable (M(q_d) then changes)
J2:
  - - 0
    - "-kap*q1*(2*phi*(L**2 + q1**2)*exp(kap**2*q1**2) - lam)/(phi*lam*(L**2 + q1**2))*p1 + q1/(phi*(L**2 + q1**2)**2)*p2"
  - - "kap*q1*(2*phi*(L**2 + q1**2)*exp(kap**2*q1**2) - lam)/(phi*lam*(L**2 + q1**2))*p1 - q1/(phi*(L**2 + q1**2)**2)*p2"
    - 0
