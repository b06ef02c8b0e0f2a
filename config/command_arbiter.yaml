command_arbiter:
  ros__parameters:
    controllers: [pid, policy]      # each publishes on cdpr/<name>/cable_forces
    active_controller: pid
    max_command_age: 0.5            # s
