# sim_node: only what differs from the defaults in sim_node/sim_node.py's PARAMETERS table
# (ros2 run cdpr_ros sim_node --ros-args --params-file config/sim_node.yaml)
# plant: point (the point mass, integration_mode) by default; -p plant:=mujoco runs MuJoCo on
# the model the robot YAML describes (box, pulleys, drums, elastic cables where it says so),
# -p mujoco_model:=<mapping.yaml> on a user's own MJCF.
sim_node:
  ros__parameters:
    expected_command_period: 0.1    # s, count gaps at the controllers' 10 Hz
