# TRPO (sb3-contrib) for CDPR4 at dt = 0.1 s in the fine-physics sim.
# Paper: default 64x64 tanh policy, 512 envs, n_steps 32, batch 128, target_kl 0.01,
# cg_max_steps 15, cg_damping 0.1, 10 critic updates, lr0 1e-3, 100 M steps.
# Here (one CPU core): the paper's hyper-parameters, 3.6 M + 1.2 M steps (~14 min), and three
# training-only changes: the out-of-bounds penalty, a tolerance curriculum (5 cm -> 1 cm over
# the first half), and precision_bonus 0.5 (the +10000 shrinks to 5000 towards the corners of
# the 1 cm box: the paper's protocol scores the error on entering it). Without the bonus the
# same run did not find the target (0 % success at 2 M steps); with 0.9 and 6 M steps it scored
# 9.3 / 8.6 / 9.8 mm instead of 8.4 / 8.7 / 8.3.
algo: trpo
name: trpo
seed: 1
n_envs: 512
total_timesteps: 3_600_000
wall_time_limit_s: 1500
lr0: 1.0e-3
env:
  dt: 0.1
  mode: fine
  out_of_bounds_penalty: 200.0
  precision_bonus: 0.5
# Training only: success tolerance from 5 cm down to the paper's 1 cm over half the run.
tolerance_curriculum: {start: 0.05, end: 0.01, fraction: 0.5}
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
  total_timesteps: 1_200_000
  wall_time_limit_s: 500
  lr0: 3.0e-4
  env:
    initial_speed: 0.5
    curriculum_radius: 0.3
