# An 8-cable variant on the same frame (four upper and four lower exit points), to check that
# nothing in the core assumes four cables.
# Required (no defaults: cdpr_ros.model.robot.REQUIRED_FIELDS): anchors, mass, tension_min,
# tension_max, max_speed, workspace. The rest default to the values written here.
name: cdpr8
frame_id: world
mass: 1.0
gravity: 9.81
tension_min: 0.0
tension_max: 15.0
drum_radius: 0.05
pulley_radius: 0.025
max_speed: 2.0
anchors:
  - [-1.154, -1.404, 3.220]
  - [1.154, -1.404, 3.220]
  - [1.154, 1.404, 3.220]
  - [-1.154, 1.404, 3.220]
  - [-1.154, -1.404, 0.0]
  - [1.154, -1.404, 0.0]
  - [1.154, 1.404, 0.0]
  - [-1.154, 1.404, 0.0]
workspace:
  min: [-1.004, -1.254, 0.15]
  max: [1.004, 1.254, 3.07]
target_bounds:
  min: [-1.154, -1.404, 0.0]
  max: [1.154, 1.404, 3.22]
