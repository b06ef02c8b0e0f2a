# PPO (continuous) for timed tracking at several control periods: ppo_track's task and
# networks, robots split evenly over dt = 0.02 ... 0.4 s, the period in the observation (13-D),
# episodes of 10 s at every rate. For the dt sweep: one policy for every control rate.
algo: ppo
name: ppo_multirate
seed: 1
n_envs: 512
total_timesteps: 12_000_000
wall_time_limit_s: 1500
lr0: 3.0e-4
train_dts: [0.02, 0.05, 0.1, 0.2, 0.3, 0.4]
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
  max_latency: 0.03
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
