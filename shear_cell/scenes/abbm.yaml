# Overdamped limit (I = 0, linear friction, a << kappa^2/D): the ABBM model.
# Velocity PDF in time is Gamma with shape c = gamma kappa omega_D / D = 0.5
# here (intermittent) and scale D/(gamma kappa).
description: ABBM limit (I 0, linear friction, a << kappa^2/D, overdamped); velocity PDF Gamma(c = 0.5)
drive:
  omega: 0.005
spring:
  kappa: 0.36
plate:
  inertia: 0.0
friction:
  law: linear
  tau0: 0.6           # N m: ABBM's offset is irrelevant; > 3 sd of the landscape (0.19 N m),
                      # so the reaction torque stays positive
  gamma: 0.1          # N m s/rad: c = 0.1 * 0.36 * 0.005 / 0.00036 = 0.5
landscape:
  law: ou
  D: 0.00036
  a: 0.01             # 1/rad, << kappa^2/D = 360
integrator:
  scheme: overdamped
  dt: 0.001
