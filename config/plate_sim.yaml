# Parameters of the `plate_sim` node (the simulated apparatus; owns the cell's /clock).
/**:
  ros__parameters:
    scene: paper               # shipped scene name or path of a scene YAML
    scene_overrides: [""]      # "section.key=value" strings, e.g. "output.rate=500.0"
    seed: 0
    real_time_factor: 1.0      # simulated s per wall s; 0 = as fast as the graph keeps up
    duration: 0.0              # s of simulated time; 0 = run until stopped
    tick_period: 0.01          # s of wall time per simulation step
    clock_rate: 100.0          # Hz of simulated time: most /clock messages per simulated second
    min_step: 0.05             # s: smallest step triggered by progress (R = 0 or held back by max_lead)
    max_step: 0.2              # s: largest step (bounds the bursts the DDS transport must absorb)
    max_lead: 0.8              # s: lead over the slowest paced node (flow control; capped at 0.9 * 1000 / rate; < motor command_latency)
    motor_lead: 0.9            # s: lead over the motor's clock (< the motor's command_latency, 1 s)
    pace_on: [motor, encoder, torque_estimator, statistics, recorder]
    settle: 1.0                # s of wall time the graph must be idle before exiting at duration
    startup_wait: 5.0          # s of wall time: no paced node on the ROS graph by then = run alone in real time
    peer_timeout: 5.0          # s of wall time without a progress report = the peer is lost
    on_peer_loss: stop         # stop (end the run cleanly, exit code 3) | wait (hold until it reports again)
    hung_timeout: 60.0         # s of wall time: with stop, a lost peer still on the ROS graph (hung, starved) holds the run this long first
