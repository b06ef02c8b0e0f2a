# TD3: what the paper calls "DDPG" (REFERENCE.md; their run: [400, 300] networks, lr0 8e-4,
# buffer 1 M, batch 256, tau 0.005, 16 envs, 10 M steps, no action noise).
# Here (one CPU core, gradient steps are the cost): [256, 256] networks, 16 envs, one gradient
# step per 16 transitions, 2 M steps planned (the shipped run stopped on its wall-time limit at
# 1.73 M), Gaussian action noise 0.1, rewards x 0.1 for the critics, and trained on the
# tracking task (dense reward) with up to 30 ms command latency: on the paper's reaching task
# (+10000 on success, rewards x 0.001) TD3 reached 0-1 % success in 25 min and scored 25 cm.
algo: td3
name: td3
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
