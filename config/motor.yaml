# Parameters of the `motor` node (ros2 param describe /motor <name> for details).
# Units: rad/s, s of simulated time.
/**:
  ros__parameters:
    profile: scene             # scene (the latched scene's drive section) | constant | steps | ramps
    speed: 0.005               # rad/s (profile scene: set to the scene's drive.omega); live: ros2 param set /motor speed 0.01
    times: [0.0]               # s, breakpoints (steps, ramps)
    speeds: [0.005]            # rad/s at the breakpoints
    ramp_step: 0.1             # s between commands along a ramp
    max_speed: 60.0            # rad/s
    command_latency: 1.0       # s: a command applies this long after it is sent (> plate_sim max_lead)
    keepalive_period: 1.0      # s
