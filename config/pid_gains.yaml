gains:
  0.02:
    kp: 63.151
    ki: 5.2143
    kd: 11.7308
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.018387
  0.05:
    kp: 41.7051
    ki: 4.9769
    kd: 8.7894
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.017905
  0.1:
    kp: 64.5882
    ki: 1.2929
    kd: 12.8485
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.012649
  0.2:
    kp: 13.8278
    ki: 18.3055
    kd: 4.8651
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.011624
  0.3:
    kp: 10.7458
    ki: 0.2754
    kd: 5.7843
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.020238
  0.5:
    kp: 6.2308
    ki: 0.0303
    kd: 2.9554
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.038178
mode: fine
note: Tuned by `cdpr-eval tune` (scipy Nelder-Mead over log gains) on the tuning set
  of cdpr_ros/evaluation/tuning.py, not on the evaluation trajectories.
