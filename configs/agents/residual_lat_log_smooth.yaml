# residual_lat_log with four times its action-rate cost (400 instead of 100 per (N m)^2 of
# change per step) and less exploration noise at the start (log_std_init -2.0, std 0.135, instead of
# -1.0, std 0.368), everything else the same: a cost on the correction's chattering (13.4 % of its
# power above 10 Hz in residual_lat_log) without paying it on the exploration noise.
# With log_std_init -1.0 the rate cost of the noise alone is about 400 * 0.5^2 * 2 * e^-2 =
# 27 per step against a log tracking term of 2-4: both seeds at 400 / -1.0 put the mean
# action at the bound (correction RMS 0.498 N m, a constant; held-out settled RMS 0.0649
# rad from 250 k steps to the end). At -2.0 the noise costs about 3.7 per step.
# MEASURED, NOT SHIPPED (README, "Configurations tried": the figures and the commands).
#   dob train --config residual_lat_log_smooth --seed K
dob:
  name: residual_lat_log_smooth
  algo: ppo
  seed: 0
  description: residual_lat_log with 4x its action-rate cost
  checkpoint_every: 500000   # a checkpoint of 128 sub-envs is about 35 MB
  env_kwargs:
    scenario: train_families_sensors
    base: two-dof
    controller: im_schedule
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 400.0  # per (N m)^2 of change per step; residual_lat_log: 100
    action_cost: 5.0         # per (N m)^2
    tracking_reward: log
    e_floor: 0.001           # rad
    reference_lag: nominal   # two-dof:im+lat (agents/registry.py IM_LAT_LOOP)
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families_sensors
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 128
  n_timesteps: 2500000
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  frame_stack: 1
  n_steps: 32
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128], log_std_init: -2.0}  # residual_lat_log: -1.0
