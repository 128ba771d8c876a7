# Parameter recovery (physics.md, last bullet): slips reach ~3 omega0, 47%
# of the moving time above omega0, so tau0, gamma and omega0 are recoverable.
description: Friction-law recovery regime (I 0.05, kappa 0.99, gamma 0.5, omega0 0.01); slips well above omega0
drive:
  omega: 0.005
spring:
  kappa: 0.99
plate:
  inertia: 0.05
friction:
  law: log
  tau0: 0.2
  gamma: 0.5
  omega0: 0.01
landscape:
  law: ou
  D: 0.0004
  a: 2.0
