# Real DDPG (SB3): one critic, no target smoothing or delayed actor updates; otherwise the
# TD3 run's networks, budget, action noise and reward scale, for an honest comparison.
algo: ddpg
name: ddpg
seed: 1
n_envs: 16
total_timesteps: 2_000_000
wall_time_limit_s: 1560
lr0: 1.0e-3
reward_scale: 0.001
action_noise: {sigma: 0.2}
env:
  dt: 0.1
  mode: fine
  out_of_bounds_penalty: 200.0
# Training only: success tolerance from 5 cm down to the paper's 1 cm over 60 % of the run.
tolerance_curriculum: {start: 0.05, end: 0.01, fraction: 0.6}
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
