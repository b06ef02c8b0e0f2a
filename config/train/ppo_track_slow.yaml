# ppo_track's task and networks at dt = 0.3 s (2 ms physics sub-steps in training), episodes
# of about 10 s, no latency: one policy for slow control rates (the dt sweep).
algo: ppo
name: ppo_track_slow
seed: 1
n_envs: 512
total_timesteps: 10_000_000
wall_time_limit_s: 1500
lr0: 3.0e-4
env:
  task: track
  dt: 0.3
  physics_dt: 0.002
  mode: fine
  max_steps: 34
  target_velocity_obs: true
  target_error_gain: 10.0
  track_max_speed: 0.6
  track_error_scale: 0.002
  out_of_bounds_penalty: 300.0
  max_latency: 0.0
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
