# TD3: what the paper calls "DDPG" (REFERENCE.md; the paper's run had no action noise):
# [400, 300] networks, lr0 8e-4, buffer 1 M, batch 256, tau 0.005, 16 envs, 10 M steps.
# Here (one CPU core, gradient steps are the cost): [256, 256] networks, 16 envs, one gradient
# step per 16 transitions, 2 M steps; Gaussian action noise 0.2 (TD3's default exploration);
# rewards x 0.001 for the critics (the +10000 of a reached target makes raw Q-values ~1e4).
algo: td3
name: td3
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
