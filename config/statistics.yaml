# Parameters of the `statistics` node.
/**:
  ros__parameters:
    window: 100000             # torque samples (100 s at 1 kHz)
    torque_min: 0.0            # N m
    torque_max: 0.3            # N m
    bins: 60
    publish_period: 1.0        # s of simulated time
    velocity_threshold: -1.0   # rad/s; < 0 = the encoder's noise floor (as the offline analysis)
    encoder_resolution: -1.0   # rad, for the noise floor; < 0 = scene encoder.resolution
    encoder_rate: 0.0          # Hz, for the noise floor; 0 = scene encoder.rate, or measured
    estimator_window: 51       # = torque_estimator window (samples)
    estimator_polyorder: 3     # = torque_estimator polyorder
    event_window: 1000         # events
    duration_min: 0.001        # s
    duration_max: 100.0        # s
    duration_bins: 50
    batch: 50
    process_period: 0.005
    poll: true                 # take the input in batches, not by per-message callbacks
