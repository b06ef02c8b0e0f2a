# model_based_controller: only what differs from the defaults in
# cdpr_ros/nodes/model_based_controller.py's PARAMETERS table (README.md lists it): nothing, so
# far. The defaults: cdpr4 at 10 Hz, timer trigger, gains from config/model_based_gains.yaml for
# 1 / control_rate, jerk feed-forward, no tension-rate limit.
#   ros2 run cdpr_ros model_based_controller --ros-args \
#       --params-file config/model_based_controller.yaml
model_based_controller:
  ros__parameters: {}
