# Parameters of the `torque_estimator` node.
/**:
  ros__parameters:
    joint_names: [motor, plate]  # joints of encoder/joint_states, found by name: [motor joint, plate joint]
    window: 51                 # samples (51 ms at 1 kHz), odd
    polyorder: 3
    kappa: -1.0                # N m/rad; < 0 = scene spring.kappa
    inertia: -1.0              # kg m^2; < 0 = scene plate.inertia
    rate: 0.0                  # Hz; 0 = scene encoder.rate, or measured from the stamps without a scene
    angle_grid: true
    grid_step: 0.001           # rad (1 mrad, as in the experiment)
    batch: 50
    process_period: 0.005
    poll: true                 # take the input in batches, not by per-message callbacks
