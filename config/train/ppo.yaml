# PPO (continuous) for CDPR4 at dt = 0.1 s in the fine-physics sim.
# Paper: ReLU pi/vf [512, 512], lr0 8e-4, gamma 0.99, gae_lambda 0.95, clip 0.2, ent_coef 5e-4,
# max_grad_norm 100, log_std_init -2, 512 envs, n_steps 32, batch 512, 20 epochs, 100 M steps.
# Here: 10 epochs (CPU budget) and the training-only out-of-bounds penalty.
algo: ppo
name: ppo
seed: 1
n_envs: 512
total_timesteps: 12_000_000
wall_time_limit_s: 1200
lr0: 8.0e-4
env:
  dt: 0.1
  mode: fine
  out_of_bounds_penalty: 200.0
hyperparams:
  n_steps: 32
  batch_size: 2048
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 5.0e-4
  max_grad_norm: 100.0
policy_kwargs:
  activation_fn: relu
  net_arch: {pi: [512, 512], vf: [512, 512]}
  log_std_init: -2.0
