pid_controller:
  ros__parameters:
    robot: cdpr4
    control_rate: 10.0              # Hz
    trigger: timer                  # timer | state (lockstep)
    output_topic: cdpr/cable_forces # cdpr/pid/cable_forces behind a command_arbiter
    controller_name: pid
    use_tuned_gains: true           # gains from config/pid_gains.yaml for 1/control_rate
    gains_file: ""
    kp: 12.0
    ki: 6.5
    kd: 10.0
    i_limit: 10.0
    gravity_ff: true
    mapping: distribution           # distribution | transpose
