# The 4-cable CDPR of config/robot_cdpr4.yaml with the end effector as the authors' second
# approximation has it (issue #24): a 10 cm, 1 kg box (solid-box inertia) with each cable tied
# to a top corner, each cable leaving over a pulley of `pulley_radius` at its exit point;
# drums of 1e-4 kg m^2 (0.04 kg at the cable: drum_inertia / drum_radius^2) and elastic
# cables (2e4 N/m, 5 N s/m while taut, a slack cable carries nothing). Only the MuJoCo plant
# models the box and the transmission; the point-mass plants read it as robot_cdpr4.yaml.
# Run: cdpr-eval --robot cdpr4_box_elastic table --plant mujoco  (mujoco-table: plant (c))
name: cdpr4_box_elastic
frame_id: world
mass: 1.0              # kg, the box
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
end_effector:
  size: [0.1, 0.1, 0.1]
  attachments:             # body frame, cable order (each cable to the corner under its anchor)
    - [-0.05, -0.05, 0.05]
    - [0.05, -0.05, 0.05]
    - [0.05, 0.05, 0.05]
    - [-0.05, 0.05, 0.05]
transmission:
  pulleys: true
  drum_inertia: 1.0e-4     # kg m^2 per drum
  cable_stiffness: 20000.0 # N/m of the whole cable
  cable_damping: 5.0       # N s/m, while taut
