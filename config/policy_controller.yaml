policy_controller:
  ros__parameters:
    robot: cdpr4
    control_rate: 10.0              # Hz (the policies were trained at 0.1 s)
    trigger: timer                  # timer | state (lockstep)
    output_topic: cdpr/cable_forces # cdpr/<name>/cable_forces behind a command_arbiter
    controller_name: policy         # "policy" = the policy's name
    policy: trpo                    # trpo | ppo | ppo_discrete | ddpg | td3 | path to a zip
    policies_dir: ""                # "" = the package's policies/
