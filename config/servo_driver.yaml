# servo_driver: only what differs from the defaults in cdpr_ros/nodes/servo_driver.py's
# PARAMETERS table (README.md lists it). The defaults run the simulated bus; for the robot:
#   bus: dynamixel, bus_config: <your servo_bus.yaml>, calibration_file: <after homing>.
#   ros2 run cdpr_ros servo_driver --ros-args --params-file config/servo_driver.yaml
servo_driver:
  ros__parameters:
    expected_command_period: 0.1    # s, count gaps at the controllers' 10 Hz
