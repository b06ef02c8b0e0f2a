# Real DDPG (SB3), same networks and budget as the TD3 run, for an honest comparison.
# Here (2-core CPU budget): 32 envs, one gradient step per 32 transitions, 25 min.
algo: ddpg
name: ddpg
seed: 1
n_envs: 32
total_timesteps: 3_000_000
wall_time_limit_s: 1500
lr0: 8.0e-4
env:
  dt: 0.1
  mode: fine
  out_of_bounds_penalty: 200.0
# Training only: success tolerance from 5 cm down to the paper's 1 cm over half the run.
tolerance_curriculum: {start: 0.05, end: 0.01, fraction: 0.5}
hyperparams:
  buffer_size: 1_000_000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  learning_starts: 10_000
  train_freq: 1
  gradient_steps: 1
policy_kwargs:
  net_arch: [400, 300]
