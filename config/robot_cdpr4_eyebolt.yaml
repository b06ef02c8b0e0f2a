# The 4-cable CDPR of config/robot_cdpr4.yaml with a 10 cm, 1 kg box whose four cables are
# tied to one point (an eye bolt or ring) at the centre of its top face, 5 cm above its centre
# of mass, with the transmission of robot_cdpr4_box_elastic.yaml (pulleys, drums of 1e-4 kg m^2,
# elastic cables 2e4 N/m, 5 N s/m). The geometry recommended for the real robot (issue #24,
# cdpr-eval box-statics): the box hangs level at every point of the workspace (its rest is
# upright; it leans only with the acceleration, atan(a / g)), the cables' tensions are the
# point mass's at the eye bolt, and the swing (2.8 Hz) is below a 10 Hz loop's Nyquist
# frequency; its yaw is free (no moment about the vertical through one tie point).
# The box controller: cdpr_ros.control.box_model_based (cable_paths: mujoco over the pulleys).
name: cdpr4_eyebolt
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
  attachments:             # body frame, cable order: all at the top face's centre
    - [0.0, 0.0, 0.05]
    - [0.0, 0.0, 0.05]
    - [0.0, 0.0, 0.05]
    - [0.0, 0.0, 0.05]
transmission:
  pulleys: true
  drum_inertia: 1.0e-4     # kg m^2 per drum
  cable_stiffness: 20000.0 # N/m of the whole cable
  cable_damping: 5.0       # N s/m, while taut
