# Same as paper, with the Gamma-marginal (CIR in phi) landscape: same
# variance D/a and correlation exp(-a |dphi|), skewed torque PDF (shape ~10).
description: Paper stick-slip regime with the Gamma landscape (shape 10), the skewed torque PDF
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
  law: gamma
  D: 0.001
  a: 1.0
  shape: 10.0
