gains:
  0.1:
    kp: 45.5373
    kd: 11.2194
    ki: 86.0344
    i_limit: 2.5
    jerk_ff: true
    max_accel: 3.0
    tuning_cost_m: 0.011748
mode: paper
note: Tuned by `cdpr-eval tune` (scipy Nelder-Mead over log gains) on the tuning set
  of cdpr_ros/evaluation/tuning.py, not on the evaluation trajectories.
objective: waypoint
command: cdpr-eval tune --controller model_based --dt 0.1 --mode paper --evals 80
  --objective waypoint --start table --restarts 20
