"""The hardware boundary (no rclpy): the servo-bus interface, drum conversions and the cable
calibration, a simulated bus over the core dynamics, and Dynamixel X-series drives."""
