# Real DDPG (SB3): one critic, no target smoothing or delayed actor updates; otherwise the
# TD3 run's task, networks, budget, action noise and reward scale, for an honest comparison.
# The shipped run was ended by its wall-time limit at 1.97 M of 2 M steps.
algo: ddpg
name: ddpg
seed: 1
n_envs: 16
total_timesteps: 2_000_000
wall_time_limit_s: 1560
lr0: 1.0e-3
reward_scale: 0.1
action_noise: {sigma: 0.1}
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
  buffer_size: 1_000_000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  learning_starts: 10_000
  train_freq: 1
  gradient_steps: 1
policy_kwargs:
  net_arch: [256, 256]
