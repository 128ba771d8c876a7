# No stochastic torque: periodic stick-slip of the log friction law alone.
description: Deterministic stick-slip (paper parameters, no landscape noise), periodic
drive:
  omega: 0.005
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
  law: none
  D: 0.0
