<?xml version="1.0" encoding="utf-8"?>
<testsuites name="idapbc check" tests="3" failures="1" errors="1" skipped="0">
  <testsuite name="idapbc check" tests="3" failures="1" errors="1" skipped="0">
    <testcase classname="idapbc.check" name="systems/pendubot.yaml">
      <failure message="condition (8) holds for k &gt; 2444.46, but the closed loop is unstable at the probe k = 4888.93 (max Re = 0.0846): eta is not exact here, so Theorem 1 does not apply" type="fail">system pendubot: verdict fail (exit code 1)
condition (8) holds for k &gt; 2444.46, but the closed loop is unstable at the probe k = 4888.93 (max Re = 0.0846): eta is not exact here, so Theorem 1 does not apply
admissible: k &gt; 2444.46
warning eta-not-exact: the Jacobian J of grad eta is not symmetric at q_d (|S| = 183.8): eta is not a function, so Theorem 1's proof does not apply and condition (8) is not sufficient; the linearization decides</failure>
    </testcase>
    <testcase classname="idapbc.check" name="systems/cable_robot.yaml">
      <system-out>system cable_robot: verdict pass (exit code 0)
condition (8) holds for k1 &gt; 0; k2 &gt; 0 and eta is exact, so Theorem 1's Lyapunov function H_d + eta exists; the linearization at the given gains is marginal (eigenvalues on the imaginary axis), so stability is not asymptotic
admissible: k1 &gt; 0; k2 &gt; 0</system-out>
    </testcase>
    <testcase classname="idapbc.check" name="tests/golden/bad.yaml">
      <error message="tests/golden/bad.yaml:4:5: V: syntax error at column 1: invalid syntax" type="invalid-input">tests/golden/bad.yaml:4:5: V: syntax error at column 1: invalid syntax</error>
    </testcase>
  </testsuite>
</testsuites>
