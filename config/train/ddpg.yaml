# Real DDPG (SB3), same networks and budget as the TD3 run, for an honest comparison.
algo: ddpg
name: ddpg
seed: 1
n_envs: 16
total_timesteps: 3_000_000
wall_time_limit_s: 1500
lr0: 8.0e-4
env:
  dt: 0.1
  mode: fine
  out_of_bounds_penalty: 200.0
hyperparams:
  buffer_size: 1_000_000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  learning_starts: 10_000
  train_freq: 1
  gradient_steps: 2
policy_kwargs:
  net_arch: [400, 300]
