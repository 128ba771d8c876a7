# Parameters of the `encoder` node (defaults: the scene's encoder section).
/**:
  ros__parameters:
    backend: sim               # sim (from ground_truth/joint_states)
    joint_names: [motor, plate]  # names in encoder/joint_states: [motor joint, plate joint]
    rate: 0.0                  # Hz; 0 = scene encoder.rate (default 1000)
    resolution: -1.0           # rad; < 0 = scene encoder.resolution (default 3e-5)
    jitter: -1.0               # s; < 0 = scene encoder.jitter (default 0)
    seed: -1                   # -1 = the scene's seed
    batch: 50
    process_period: 0.005
    poll: true                 # take the input in batches, not by per-message callbacks
