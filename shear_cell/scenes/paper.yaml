# The paper's intermittent stick-slip regime (physics.md, "Choosing scene
# parameters"): plate moving ~36% of the time, slips up to ~0.5 rad/s,
# torque mean ~0.107 N m, phi_c = 1/a ~ 1 rad.
description: Paper stick-slip regime (I 0.01, kappa 0.36, omega_D 0.005 rad/s, log friction, OU landscape, phi_c 1 rad)
drive:
  omega: 0.005        # rad/s
spring:
  kappa: 0.36         # N m/rad
plate:
  inertia: 0.01       # kg m^2 (period T ~ 1 s)
friction:
  law: log
  tau0: 0.1           # N m
  gamma: 0.01         # N m s/rad
  omega0: 0.1         # rad/s
landscape:
  law: ou
  D: 0.001            # N^2 m^2/rad
  a: 1.0              # 1/rad
