# sim_node parameters (ros2 run cdpr_ros sim_node --ros-args --params-file config/sim_node.yaml)
sim_node:
  ros__parameters:
    robot: cdpr4                    # config/robot_<name>.yaml, or a path
    frame_id: world
    initial_position: [0.0, 0.0, 1.0]   # m
    integration_mode: fine          # fine | paper
    physics_rate: 1000.0            # Hz, fine-integrator sub-steps
    state_rate: 100.0               # Hz (real time)
    marker_rate: 10.0               # Hz, 0 = off
    lockstep: false                 # true: advance one control_period per command, publish /clock
    control_period: 0.1             # s (lockstep)
    lockstep_timeout: 1.0           # s of wall time before stepping with the held command
    hold_until_first_command: true  # drives braked until the first valid command
    expected_command_period: 0.1    # s, counts gaps in real time (0 = off)
    sensor_noise: 0.0               # m
    actuation_noise: 0.0            # N
    mass_error: 0.0                 # true mass / model mass - 1
