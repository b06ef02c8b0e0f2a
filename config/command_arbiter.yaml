# command_arbiter: only what differs from the defaults in cdpr_ros/nodes/command_arbiter.py's
# PARAMETERS table (controllers [pid, policy], active_controller pid, fallback_controllers []
# (no failover: a silent active controller stops forwarding), max_command_age 0.5 s,
# stale_periods 2): nothing, so far.
command_arbiter:
  ros__parameters: {}
