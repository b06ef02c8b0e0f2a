# A user's own MJCF as the MuJoCo plant (cdpr_ros.model.mujoco_mjcf.load_mjcf):
#   make_plant(robot, mode="mujoco", mjcf="config/mujoco_mapping_example.yaml")
# Checked at load against the robot description: cable count, exit points, gravity, mass.
#
# This one maps a model of the authors' shape (tests/test_mujoco_mjcf.py builds one): a box on a
# free joint, each cable a spatial tendon from a box corner over two pulley cylinders down to a
# slider (a drum, reflected to the cable) driven by a motor; the tendons are elastic
# (stiffness > 0; the free length is the upper value of springlength="0 L0").
model: my_cdpr.xml           # the MJCF file; a relative path is from this file's folder
end_effector: box            # the end effector's body; it must have a free joint
cables:                      # one per cable, in the robot description's anchor order
  - {tendon: cable0, actuator: motor0}
  - {tendon: cable1, actuator: motor1}
  - {tendon: cable2, actuator: motor2}
  - {tendon: cable3, actuator: motor3}
# N of cable tension per unit of control: the plant sets ctrl = tension / tension_per_ctrl.
# Here -1: the sliders' axes point up (towards the pulleys), so a motor pulls its cable with a
# negative control (ctrlrange="-15 0"). The load says which value an actuator's gear, gain and
# moment arm give when the mapping disagrees. One number, or a list with one per cable.
tension_per_ctrl: -1.0
exit_tolerance: 0.05         # m: each tendon passes a site or wrap geom this near its exit point
