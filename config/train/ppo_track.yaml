# PPO (continuous) for timed tracking (cdpr_ros.rl.tracking_task) at dt = 0.1 s, fine physics.
# Not in the paper: its policies reach fixed targets and lag a moving reference by ~6 cm.
# Random smooth references up to 0.6 m/s, 12-D observation (reference velocity included, the
# target slot holding 10 x the position error), reward -ln(1 + e / 2 mm) on the distance e
# to the reference at the next control instant, 100-step episodes. No command latency in
# training (max_latency: 0.03 gave 5.1 mm instead of 2.4 mm on the circle, and still lost
# 3.6 cm at 30 ms): this policy wants a command applied within ~10 ms of its state.
algo: ppo
name: ppo_track
seed: 1
n_envs: 512
total_timesteps: 12_000_000
wall_time_limit_s: 1500
lr0: 3.0e-4
env:
  task: track
  dt: 0.1
  mode: fine
  max_steps: 100
  target_velocity_obs: true
  target_error_gain: 10.0
  track_max_speed: 0.6
  track_error_scale: 0.002
  out_of_bounds_penalty: 300.0
hyperparams:
  n_steps: 32
  batch_size: 4096
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
policy_kwargs:
  activation_fn: tanh
  net_arch: {pi: [64, 64], vf: [64, 64]}
  log_std_init: -1.0
