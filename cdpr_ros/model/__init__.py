"""The robot: its description, cable kinematics, tension distribution and the plant dynamics."""
