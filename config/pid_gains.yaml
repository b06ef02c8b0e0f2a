gains:
  0.1:
    kp: 64.5882
    ki: 1.2929
    kd: 12.8485
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.012649
mode: fine
note: Tuned by `cdpr-eval tune` (scipy Nelder-Mead over log gains) on the tuning set
  of cdpr_ros/tuning.py, not on the evaluation trajectories.
