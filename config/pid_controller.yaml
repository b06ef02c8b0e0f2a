# pid_controller: only what differs from the defaults in cdpr_ros/nodes/pid_controller.py's
# PARAMETERS table (README.md lists it): nothing, so far. The defaults: cdpr4 at 10 Hz, timer
# trigger, gains from config/pid_gains.yaml for 1 / control_rate, distribution mapping.
#   ros2 run cdpr_ros pid_controller --ros-args --params-file config/pid_controller.yaml
pid_controller:
  ros__parameters: {}
