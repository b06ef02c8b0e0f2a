gains:
  0.1:
    kp: 98.4586
    ki: 0.312
    kd: 19.8291
    gravity_ff: true
    mapping: distribution
    accel_ff: true
    i_limit: 10.0
    tuning_cost_m: 0.001108
mode: paper
note: Tuned by `cdpr-eval tune` (scipy Nelder-Mead over log gains) on the tuning set
  of cdpr_ros/evaluation/tuning.py, not on the evaluation trajectories.
objective: waypoint
command: cdpr-eval tune --controller pid --dt 0.1 --mode paper --evals 80 --objective
  waypoint --start table --restarts 20
