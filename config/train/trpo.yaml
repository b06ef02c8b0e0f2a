# TRPO (sb3-contrib) for CDPR4 at dt = 0.1 s in the fine-physics sim.
# Paper: default 64x64 tanh policy, 512 envs, n_steps 32, batch 128, target_kl 0.01,
# cg_max_steps 15, cg_damping 0.1, 10 critic updates, lr0 1e-3, 100 M steps.
algo: trpo
name: trpo
seed: 1
n_envs: 512
total_timesteps: 12_000_000
wall_time_limit_s: 1080
lr0: 1.0e-3
env:
  dt: 0.1
  mode: fine
  out_of_bounds_penalty: 200.0
hyperparams:
  n_steps: 32
  batch_size: 128
  target_kl: 0.01
  cg_max_steps: 15
  cg_damping: 0.1
  n_critic_updates: 10
  gamma: 0.99
# Fine-tuning stage of the paper: random initial velocity and starts near the target.
finetune:
  total_timesteps: 3_000_000
  wall_time_limit_s: 240
  lr0: 3.0e-4
  env:
    initial_speed: 0.5
    curriculum_radius: 0.3
