"""State estimation on the robot side: end-effector position and velocity from the encoders."""
