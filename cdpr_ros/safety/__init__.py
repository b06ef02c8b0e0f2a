"""The safety layer at the robot boundary: command acceptance, watchdog, e-stop, workspace guard
and the recent-window status, shared by the simulated robot and a hardware driver (no rclpy)."""
