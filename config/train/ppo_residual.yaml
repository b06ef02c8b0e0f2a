# PPO residual policy on the model-based controller (cdpr_ros.rl.residual_task): the action
# adds up to residual_accel m/s^2 per axis to the acceleration the controller asks of the
# cables, times (0.1 s / dt)^2 at periods above 0.1 s. One policy for every control period of
# issue #14 (train_dts, the period in the observation), trained under per-episode domain
# randomisation: true mass U(0.75, 1.25) x the model's, each command late by U(0, 30 ms) (at
# most half the period), 0.5 mm position and 0.1 N tension noise. Timed tracking of random
# smooth references (up to 0.6 m/s, one episode in five a 0.4 m jump), reward
# -ln(1 + e / 1 mm), 10 s episodes.
# Runs before this one (their numbers are in the README): without residual_dt_ref two seeds
# gave 0.4 mm at 0.1 s but 8-11 mm at 0.2 s and 25-27 mm at 0.3 s (the policy's imprecision
# costs dt^2 in position); with it but exploring from log_std -1.6 (action std 0.20, here
# -2.3, std 0.10) the circle at 10 Hz gave 6.3 mm.
algo: ppo
name: ppo_residual
seed: 1
n_envs: 500
total_timesteps: 6_000_000
wall_time_limit_s: 1750
lr0: 3.0e-4
train_dts: [0.02, 0.05, 0.1, 0.2, 0.3]
env:
  task: track
  base: model_based
  residual_accel: 3.0
  residual_dt_ref: 0.1
  dt: 0.1
  mode: fine
  max_steps: 100
  target_velocity_obs: true
  track_max_speed: 0.6
  track_error_scale: 0.001
  out_of_bounds_penalty: 300.0
  max_latency: 0.03
  mass_range: 0.25
  realism: {sensor_noise: 0.0005, actuation_noise: 0.1}
hyperparams:
  n_steps: 64
  batch_size: 8000
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
policy_kwargs:
  activation_fn: tanh
  net_arch: {pi: [64, 64], vf: [64, 64]}
  log_std_init: -2.3
