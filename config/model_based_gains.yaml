gains:
  0.02:
    kp: 1548.6192
    kd: 63.2188
    ki: 12286.4981
    i_limit: 2.5
    jerk_ff: true
    max_accel: 3.0
    tuning_cost_m: 0.012954
  0.05:
    kp: 339.3543
    kd: 28.3593
    ki: 1803.0816
    i_limit: 2.5
    jerk_ff: true
    max_accel: 3.0
    tuning_cost_m: 0.013356
  0.1:
    kp: 70.6406
    kd: 13.2776
    ki: 347.4337
    i_limit: 2.5
    jerk_ff: true
    max_accel: 3.0
    tuning_cost_m: 0.00672
  0.2:
    kp: 21.1133
    kd: 7.0785
    ki: 43.1231
    i_limit: 2.5
    jerk_ff: true
    max_accel: 3.0
    tuning_cost_m: 0.008337
  0.3:
    kp: 9.3268
    kd: 4.7089
    ki: 0.0004
    i_limit: 2.5
    jerk_ff: true
    max_accel: 3.0
    tuning_cost_m: 0.006822
  0.5:
    kp: 3.3347
    kd: 2.8186
    ki: 0.0023
    i_limit: 2.5
    jerk_ff: true
    max_accel: 3.0
    tuning_cost_m: 0.012031
mode: fine
note: Tuned by `cdpr-eval tune` (scipy Nelder-Mead over log gains) on the tuning set
  of cdpr_ros/evaluation/tuning.py, not on the evaluation trajectories.
