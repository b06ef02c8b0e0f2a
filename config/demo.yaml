# Parameters of the demo graph (make demo, launch/demo.launch.py). One file for every node,
# keyed by node name; only what differs from each node's defaults (README: parameter tables).
sim_node:
  ros__parameters:
    initial_position: [0.5, 0.0, 1.0]   # the circle's start, m
    expected_command_period: 0.1        # count gaps at 10 Hz
pid_controller:
  ros__parameters:
    output_topic: cdpr/pid/cable_forces
trajectory_publisher:
  ros__parameters:
    running: false                      # the demo starts each segment by parameter
# The hardware side (cdpr-demo --robot servo): the same boundary over a servo bus. bus: sim is
# the simulated bus over the core dynamics; set bus: dynamixel (and bus_config) for the robot.
servo_driver:
  ros__parameters:
    initial_position: [0.5, 0.0, 1.0]   # the calibration pose, m
    expected_command_period: 0.1
