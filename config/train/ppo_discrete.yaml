# PPO (discrete, 11 tension levels per cable) for CDPR4 at dt = 0.1 s in the fine-physics sim.
# Paper: ReLU pi/vf [512, 512], lr0 8e-4, gamma 0.99, gae_lambda 0.95, clip 0.2, ent_coef 5e-4,
# max_grad_norm 100, 512 envs, n_steps 32, batch 512, 20 epochs, 100 M steps.
# Here (2-core CPU budget): TRPO's 64x64 tanh networks, 10 epochs, log_std_init 0 (the paper's -2
# starts with 7.5 N on every cable, which lifts the mass out of the box before it explores),
# lr0 1e-3 and no entropy bonus (lr0 3e-4 with ent_coef 5e-4 reached 6 % success in 20 min),
# and the training-only out-of-bounds penalty.
algo: ppo_discrete
name: ppo_discrete
seed: 1
n_envs: 512
total_timesteps: 12_000_000
wall_time_limit_s: 1200
lr0: 1.0e-3
env:
  dt: 0.1
  mode: fine
  out_of_bounds_penalty: 200.0
# Training only: success tolerance from 5 cm down to the paper's 1 cm over half the run.
tolerance_curriculum: {start: 0.05, end: 0.01, fraction: 0.5}
hyperparams:
  n_steps: 32
  batch_size: 4096
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 100.0
policy_kwargs:
  activation_fn: tanh
  net_arch: {pi: [64, 64], vf: [64, 64]}
