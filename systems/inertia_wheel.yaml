name: inertia_wheel
description: >
  Inertia wheel pendulum: a pendulum (angle q1 from the upward vertical) carrying a
  motor-driven disk (absolute angle q2); the motor torque acts between pendulum and disk.
  With absolute angles M = diag(I1, I2), V = m3 (cos q1 - 1) and G = [-1, 1]^T
  (the pairing M = [[I1, I2], [I2, I2]] belongs to the relative disk angle, with G = [0, 1]^T).
  Constant M_d = [[a1, a2], [a2, a3]] as in Ortega et al. (2002); (4) holds with J2 = 0
  since M and M_d are constant. G_perp = [1, 1], G_perp M_d M^-1 = [(a1 + a2)/I1, (a2 + a3)/I2],
  so the invariant of (6) is linear: z = q2 + gam1 q1, gam1 = -I1 (a2 + a3)/(I2 (a1 + a2)),
  valid identically in q. q_d = (0, 0) upright.
  A gain exists iff a1 + a2 < 0 (Finsler scalar -m3 (a1 + a2)/I1), the same condition under
  which Ortega et al.'s particular solution I1 m3/(a1 + a2) cos q1 of (5) has a minimum at q1 = 0.
source: >
  Model and M_d structure: Ortega, Spong, Gomez-Estern, Blankenstein, "Stabilization of a
  class of underactuated mechanical systems via interconnection and damping assignment",
  IEEE TAC 47(8), 2002 (reproduced from memory, in absolute coordinates; not checked
  against the original text). Theorem 1 of Harandi & Taghirad applied with V_d = V_dh only.
  All numbers are illustrative (see systems/DERIVATIONS.md).
coordinates: [q1, q2]
units:   # angles; the numbers are illustrative, without units
  coordinates: {q1: rad, q2: rad}
  note: "q1, q2 are angles; the file states no unit of time or of the motor torque u (illustrative numbers)"
parameters:
  I1: 1          # not printed: illustrative pendulum inertia about the pivot
  I2: "1/10"     # not printed: illustrative disk inertia
  m3: 10         # not printed: illustrative m-bar g l (gravity torque coefficient)
  a1: 1          # not printed: design constant, a1 > 0
  a2: -2         # not printed: design constant, a1 + a2 < 0 (needed for a gain to exist)
  a3: 5          # not printed: design constant, a1 a3 > a2^2 (M_d > 0)
  gam1: "-I1*(a2 + a3)/(I2*(a1 + a2))"   # derived from (6): 30
M: [["I1", 0], [0, "I2"]]
V: "m3*(cos(q1) - 1)"
G: [[-1], [1]]
G_perp: [[1, 1]]
Md: [["a1", "a2"], ["a2", "a3"]]
invariants:
  - {expr: "q2 + gam1*q1", gain: k}
equilibrium: {q1: 0, q2: 0}
