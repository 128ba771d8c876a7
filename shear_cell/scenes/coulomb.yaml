# Coulomb limit: constant kinetic friction, static threshold higher by
# static_excess, no noise. Slip duration T - (2/w) arctan(dtau w/(kappa omega_D)).
description: Coulomb friction with a static excess (no velocity dependence, no noise), closed-form slips
drive:
  omega: 0.005
spring:
  kappa: 0.36
plate:
  inertia: 0.01
friction:
  law: coulomb
  tau0: 0.1
  gamma: 0.0
  static_excess: 0.01  # N m
landscape:
  law: none
  D: 0.0
