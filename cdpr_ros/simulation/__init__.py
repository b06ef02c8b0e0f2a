"""Running a plant as a robot: the real-time and lockstep steppers and their safety holds."""
