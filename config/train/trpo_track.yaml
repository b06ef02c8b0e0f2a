# TRPO (sb3-contrib) for timed tracking: ppo_track's task (cdpr_ros.rl.tracking_task, 12-D
# observation, random references) with TRPO's default 64x64 tanh policy.
# Critic minibatches of 2048 instead of the paper's 128 (16 times fewer critic steps per
# iteration: TRPO's time here went into its critic). The shipped run shared two cores with two
# other trainings and its wall-time limit ended it at 4.34 M of the 10 M planned steps (25 min),
# with the learning rate still at ~0.6 lr0: a rerun on an idle core gets further and is a
# different policy. A first run with up to 30 ms command latency scored 9.2 / 9.0 / 8.2 mm.
algo: trpo
name: trpo_track
seed: 1
n_envs: 512
total_timesteps: 10_000_000
wall_time_limit_s: 1500
lr0: 1.0e-3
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
hyperparams:
  n_steps: 32
  batch_size: 2048
  target_kl: 0.01
  cg_max_steps: 15
  cg_damping: 0.1
  n_critic_updates: 10
  gamma: 0.99
  gae_lambda: 0.95
