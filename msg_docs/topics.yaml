# The topic contract of shear_cell (machine-readable; prose in README.md here).
# Every topic any node publishes or subscribes to is listed, with its type,
# QoS, nominal rate, producer(s) and consumer(s). test/test_topic_contract.py
# fails when the code and this file disagree.
#
# Names: relative names (encoder/joint_states) are resolved under the node's
# namespace, so `--ros-args -r __ns:=/cell2` moves a whole cell
# (/cell2/encoder/joint_states); without a namespace they are the absolute
# names bags have always carried (/encoder/joint_states). /clock and
# /diagnostics are global; a cell under a namespace remaps /clock to
# <namespace>/clock (shear-cell bringup --namespace and the launch file's
# namespace:= do it), so each simulated cell keeps its own time.
#
# QoS profiles used below:
#   reliable_deep:  RELIABLE, VOLATILE, KEEP_LAST depth 1000
#   latched:        RELIABLE, TRANSIENT_LOCAL, KEEP_LAST depth 1
#   reports:        RELIABLE, TRANSIENT_LOCAL, KEEP_LAST depth 100 (the readers of a
#                   latched topic many nodes write: on joining they get each writer's
#                   latest; reports of several writers arriving together all stay
#                   in the reader's history until taken, where depth 1 kept only
#                   the newest of them)
#   clock:          RELIABLE, VOLATILE, KEEP_LAST depth 100
#   diagnostics:    RELIABLE, VOLATILE, KEEP_LAST depth 100
#   time_source:    BEST_EFFORT, VOLATILE, KEEP_LAST depth 1 (what rclpy's
#                   TimeSource uses for /clock when use_sim_time is true)
# A topic's subscribers use `qos`, or one of `subscriber_qos` when listed.
# Topics every rclpy node creates by itself (`infrastructure_topics`) are
# not part of the contract.
# Units are SI (REP 103): rad, rad/s, rad/s^2, N m, s.
qos_profiles:
  reliable_deep: {reliability: reliable, durability: volatile, history: keep_last, depth: 1000}
  latched: {reliability: reliable, durability: transient_local, history: keep_last, depth: 1}
  reports: {reliability: reliable, durability: transient_local, history: keep_last, depth: 100}
  clock: {reliability: reliable, durability: volatile, history: keep_last, depth: 100}
  diagnostics: {reliability: reliable, durability: volatile, history: keep_last, depth: 100}
  time_source: {reliability: best_effort, durability: volatile, history: keep_last, depth: 1}

infrastructure_topics: [/rosout, /parameter_events]

topics:
  /clock:
    type: rosgraph_msgs/msg/Clock
    qos: clock
    subscriber_qos: [clock, time_source]
    rate: "plate_sim: after a simulation step, at most clock_rate per second of simulated time (default 100 Hz) and at most once per step (tick_period, default 100 Hz of wall time), stamped with the simulated time reached after that step's ground truth was published (the final time of a run is always sent); simulate: output.rate"
    producers: [plate_sim, simulate]
    consumers: [motor, encoder, torque_estimator, statistics, recorder]
    frame: null
    fields:
      clock: "simulated time of the cell (s, ns resolution); every node of the cell but plate_sim runs with use_sim_time; under a namespace the cell's nodes remap /clock to <namespace>/clock"

  shear_cell/scene:
    type: std_msgs/msg/String
    qos: latched
    rate: "once (latched)"
    producers: [plate_sim, simulate]
    consumers: [recorder, motor, encoder, torque_estimator, statistics]
    frame: null
    fields:
      data: "YAML of the fully resolved scene (every parameter, SI units) plus the seed; documents how a bag was made"

  motor/command:
    type: geometry_msgs/msg/TwistStamped
    qos: reliable_deep
    rate: "on change (and 1 Hz keep-alive)"
    producers: [motor, simulate]
    consumers: [plate_sim, recorder]
    frame: motor
    fields:
      header.stamp: "simulated time from which the command applies (zero-order hold) (s); the motor stamps it command_latency ahead of its clock so plate_sim (whose lead is bounded, see /shear_cell/progress) applies it exactly there"
      twist.angular.z: "commanded motor angular velocity omega_D (rad/s), positive = drive direction"

  ground_truth/joint_states:
    type: sensor_msgs/msg/JointState
    qos: reliable_deep
    rate: "scene output.rate (default 1000 Hz of simulated time)"
    producers: [plate_sim, simulate]
    consumers: [encoder, recorder]
    frame: null
    fields:
      header.stamp: "simulated time of the state (s)"
      name: "[motor, spring, plate]"
      position: "[theta_D motor angle (rad), spring stretch theta_D - phi (rad), phi plate angle (rad)]"
      velocity: "[omega_D (rad/s), omega_D - phi' (rad/s), phi' plate velocity (rad/s)]"
      effort: "[kappa*stretch spring torque on the motor (N m), same on the plate (N m), tau = tau_d + tau_s granular reaction torque (N m)]"

  ground_truth/friction:
    type: sensor_msgs/msg/JointState
    qos: reliable_deep
    rate: "scene output.rate (default 1000 Hz of simulated time)"
    producers: [plate_sim, simulate]
    consumers: [recorder]
    frame: null
    fields:
      header.stamp: "simulated time (s), equal to the matching /ground_truth/joint_states stamp"
      name: "[tau_d, tau_s]"
      effort: "[tau_d(phi') deterministic friction torque (N m), tau_s(phi) stochastic torque (N m)]"

  encoder/joint_states:
    type: sensor_msgs/msg/JointState
    qos: reliable_deep
    rate: "encoder.rate (default 1000 Hz)"
    producers: [encoder, simulate]
    consumers: [torque_estimator, recorder]
    frame: null
    fields:
      header.stamp: "sample time (s), including timing jitter when enabled"
      name: "the encoder's joint_names (default [motor, plate]); consumers find their joints by name (their joint_names), in any order, among other joints"
      position: "[theta_D, phi] quantized to encoder.resolution (rad, default 3e-5), in the order of name"

  torque/estimate:
    type: geometry_msgs/msg/WrenchStamped
    qos: reliable_deep
    rate: "encoder.rate (one per encoder sample, delayed by half the smoothing window; the last half window is sent, by the offline edge fit, when the node is stopped)"
    producers: [torque_estimator]
    consumers: [statistics, recorder]
    frame: plate
    fields:
      header.stamp: "sample time the estimate refers to (s)"
      wrench.torque.z: "tau = kappa (theta_D - phi) - I phi'' reaction torque of the granular medium (N m)"

  torque/plate_velocity:
    type: geometry_msgs/msg/TwistStamped
    qos: reliable_deep
    rate: "encoder.rate (same stamps as /torque/estimate)"
    producers: [torque_estimator]
    consumers: [statistics, recorder]
    frame: plate
    fields:
      header.stamp: "sample time (s)"
      twist.angular.z: "smoothed plate angular velocity phi' (rad/s)"
      twist.angular.x: "smoothed plate angle phi (rad)"
      twist.angular.y: "smoothed plate angular acceleration phi'' (rad/s^2)"

  torque/angle_grid:
    type: geometry_msgs/msg/WrenchStamped
    qos: reliable_deep
    rate: "one per grid.step of plate angle (default 1 mrad)"
    producers: [torque_estimator]
    consumers: [recorder]
    frame: plate
    fields:
      header.stamp: "interpolated time the plate crossed the grid angle (s)"
      wrench.force.x: "grid angle phi_i (rad)"
      wrench.torque.z: "tau(phi_i) linearly interpolated between samples (N m)"

  statistics/torque_pdf:
    type: std_msgs/msg/Float64MultiArray
    qos: reliable_deep
    rate: "statistics.publish_period (default 1 s)"
    producers: [statistics]
    consumers: [recorder]
    frame: null
    fields:
      layout.dim: "[{label: edges, size: n+1}, {label: density, size: n}, {label: summary, size: 5}]"
      data: "bin edges (N m), then probability density (1/(N m)) integrating to 1, then [count, mean (N m), std (N m), skewness, gamma_shape]"

  statistics/slip_event:
    type: std_msgs/msg/Float64MultiArray
    qos: reliable_deep
    rate: "one per completed slip event"
    producers: [statistics]
    consumers: [recorder]
    frame: null
    fields:
      layout.dim: "[{label: event, size: 5}]"
      data: "[t_start (s), duration (s), size = angular extension (rad), torque_drop (N m), peak_velocity (rad/s)]"

  statistics/duration_pdf:
    type: std_msgs/msg/Float64MultiArray
    qos: reliable_deep
    rate: "one per completed slip event"
    producers: [statistics]
    consumers: [recorder]
    frame: null
    fields:
      layout.dim: "[{label: edges, size: n+1}, {label: density, size: n}]"
      data: "log-spaced bin edges of slip duration (s), then probability density (1/s) integrating to 1 over the rolling window of events"

  shear_cell/progress:
    type: std_msgs/msg/Header
    qos: latched
    subscriber_qos: [reports]
    rate: "at most 1 / progress_period (default 100 Hz) of wall time per node, when it changes, and at least every 0.5 s (heartbeat)"
    producers: [motor, encoder, torque_estimator, statistics, recorder]
    consumers: [plate_sim, recorder]
    frame: null
    fields:
      frame_id: "fully qualified name of the reporting node (e.g. /cell2/encoder)"
      stamp: "simulated time (s) up to which the node has processed all its input (motor: its clock); -1 s = ready (every endpoint matched), nothing processed yet. plate_sim never runs more than max_lead ahead of the slowest node (flow control: no queue overflows at any real_time_factor); a node silent for plate_sim's peer_timeout is lost (supervision); the recorder reports what it has taken from its readers (written to the bag within write_period)"

  /diagnostics:
    type: diagnostic_msgs/msg/DiagnosticArray
    qos: diagnostics
    rate: "1 Hz of wall time per node, and at once when the recorder stops recording (disk full)"
    producers: [motor, plate_sim, encoder, torque_estimator, statistics, recorder]
    consumers: [recorder]
    frame: null
    fields:
      status: "one DiagnosticStatus per node: level, name = fully qualified node name, values = rates (Hz), message counts, drops, unusable input per reason, last error; plate_sim adds one status per lost peer (name = the peer's, level STALE while it is still listed on the ROS graph, ERROR once gone); a recorder that cannot write (disk full, file size limit) publishes ERROR with the reason and what the bag kept as message, value recording = stopped, then exits (code 4)"
