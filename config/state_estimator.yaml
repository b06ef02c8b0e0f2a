# state_estimator: only what differs from the defaults in cdpr_ros/nodes/state_estimator.py's
# PARAMETERS table (README.md lists it): nothing, so far. The defaults: cdpr4, 12-bit encoders
# on 0.05 m drums (length_noise 50 um), velocity filter acceleration_noise 0.1 m/s^1.5, reset
# after a 0.1 s gap, WARN above a 5 mm length residual.
#   ros2 run cdpr_ros state_estimator --ros-args --params-file config/state_estimator.yaml
state_estimator:
  ros__parameters: {}
