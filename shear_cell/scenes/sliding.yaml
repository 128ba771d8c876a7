# Fast drive: omega_D = 1 rad/s >> omega0, steady sliding is stable.
description: Steady sliding (omega_D 1 rad/s >> omega0), torque fluctuations from the landscape only
drive:
  omega: 1.0
spring:
  kappa: 0.36
plate:
  inertia: 0.01
friction:
  law: log
  tau0: 0.1
  gamma: 0.01
  omega0: 0.1
landscape:
  law: ou
  D: 0.001
  a: 1.0
