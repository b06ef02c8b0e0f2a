# box_model_based_controller: only what differs from the defaults in
# cdpr_ros/nodes/box_model_based_controller.py's PARAMETERS table (docs/contract.md lists it):
# the box robot (corner attachments, pulleys, drum inertia, elastic cables) that sim_node's
# MuJoCo plant runs. Its state is cdpr/odometry (the box's orientation).
#   ros2 run cdpr_ros sim_node --ros-args -p plant:=mujoco -p robot:=cdpr4_box_elastic
#   ros2 run cdpr_ros box_model_based_controller --ros-args \
#       --params-file config/box_model_based_controller.yaml
box_model_based_controller:
  ros__parameters:
    robot: cdpr4_box_elastic
