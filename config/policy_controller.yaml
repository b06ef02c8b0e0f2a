# policy_controller: only what differs from the defaults in cdpr_ros/nodes/policy_controller.py's
# PARAMETERS table (README.md lists it): nothing, so far. The defaults: the trpo policy of
# policies/manifest.json (its pickle-free export trpo.npz + trpo.policy.json; SB3 zips are never
# loaded by the node) on cdpr4 at 10 Hz (its training period), timer trigger. Policies of your
# own: list their exports in a manifest and name it with trusted_manifest (read-only).
#   ros2 run cdpr_ros policy_controller --ros-args --params-file config/policy_controller.yaml
policy_controller:
  ros__parameters: {}
