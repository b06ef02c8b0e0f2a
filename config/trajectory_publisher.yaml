# trajectory_publisher: only what differs from the defaults in
# cdpr_ros/nodes/trajectory_publisher.py's PARAMETERS table (README.md lists it): nothing, so
# far. The defaults: the paper's circle, timed (10 s + 2 s of ramps) at 50 Hz, running.
#   ros2 run cdpr_ros trajectory_publisher --ros-args --params-file config/trajectory_publisher.yaml
trajectory_publisher:
  ros__parameters: {}
