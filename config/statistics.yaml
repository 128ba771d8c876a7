# Parameters of the `statistics` node.
/**:
  ros__parameters:
    window: 100000             # torque samples (100 s at 1 kHz)
    torque_min: 0.0            # N m
    torque_max: 0.3            # N m
    bins: 60
    publish_period: 1.0        # s of simulated time
    velocity_threshold: 0.001  # rad/s
    event_window: 1000         # events
    duration_min: 0.001        # s
    duration_max: 100.0        # s
    duration_bins: 50
    batch: 50
    process_period: 0.005
    poll: true                 # take the input in batches, not by per-message callbacks
