# The 4-cable under-constrained CDPR of the paper (REFERENCE.md). SI units (REP 103).
# Required (no defaults: cdpr_ros.model.robot.REQUIRED_FIELDS): anchors, mass, tension_min,
# tension_max, max_speed, workspace. The rest default to the values written here.
name: cdpr4
frame_id: world
mass: 1.0              # kg, end effector as a point mass
gravity: 9.81          # m/s^2, along -z
tension_min: 0.0       # N, cables only pull
tension_max: 15.0      # N, servomotor limit
drum_radius: 0.05      # m
pulley_radius: 0.025   # m
max_speed: 2.0         # m/s per axis; only the `paper` integration mode clips to it
# Cable exit points (world frame, m), cable 1 first.
anchors:
  - [-1.154, -1.404, 3.220]
  - [1.154, -1.404, 3.220]
  - [1.154, 1.404, 3.220]
  - [-1.154, 1.404, 3.220]
# Position bounds of the end effector: leaving them ends an episode (15 cm margin to the frame).
workspace:
  min: [-1.004, -1.254, 0.15]
  max: [1.004, 1.254, 3.07]
# Bounds of the paper's target sampling (the whole frame; ~30 % of it is outside `workspace`).
target_bounds:
  min: [-1.154, -1.404, 0.0]
  max: [1.154, 1.404, 3.22]
