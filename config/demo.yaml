# Parameters of the demo graph (make demo). One file for every node, keyed by node name.
sim_node:
  ros__parameters:
    robot: cdpr4
    initial_position: [0.5, 0.0, 1.0]   # the circle's start, m
    integration_mode: fine
    physics_rate: 1000.0
    state_rate: 100.0
    marker_rate: 10.0
    expected_command_period: 0.1        # count gaps at 10 Hz
pid_controller:
  ros__parameters:
    control_rate: 10.0
    output_topic: cdpr/pid/cable_forces
    controller_name: pid
    use_tuned_gains: true
ppo_track:
  ros__parameters:
    control_rate: 10.0
    policy: ppo_track
trpo:
  ros__parameters:
    control_rate: 10.0
    policy: trpo
trajectory_publisher:
  ros__parameters:
    trajectory: circle
    mode: timed
    rate: 50.0
    running: false                      # the demo starts each segment by parameter
command_arbiter:
  ros__parameters:
    active_controller: pid
    max_command_age: 0.5
