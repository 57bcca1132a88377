# residual_lat_log with four times its action-rate cost (400 instead of 100 per (N m)^2 of
# change per step) and less exploration noise at the start (log_std_init -2.0, std 0.135,
# instead of -1.0, std 0.368), everything else the same: a cost on the correction's
# chattering (13.4 % of its power above 10 Hz in residual_lat_log) that the exploration
# noise does not pay. At log_std_init -1.0 the noise alone pays about
# 400 * 0.5^2 * 2 * e^-2 = 27 per step of rate cost (an estimate). The log tracking term is
# about 1.7 per step (the base alone, the settled steps of 16 draws of the mixture). Both
# seeds at 400 / -1.0 drove the mean action past the bound: the correction was a constant
# 0.498 N m RMS, and the held-out settled RMS stayed at 0.0649 rad from 250 k steps to the
# end. At -2.0 the noise pays about 3.7 per step.
# MEASURED, NOT SHIPPED. Two seeds, validation draws only (README, "Configurations tried":
# the figures and the commands). The control is this file with action_rate_cost 100: only
# log_std_init differs from residual_lat_log, and it ties residual_lat_log (-2.4 %, -1.3 %,
# -1.2 %, CIs including 0). Against that control, the rate cost of 400 costs settled RMS:
# +10.3 % [+2.8, +20.0] on the held-out mixture, +16.5 % [+3.3, +32.6] on train and +3.9 %
# [-4.6, +9.7] on train_families (seed 200000). The correction's HF fraction falls from
# 15-27 % to 6-14 %, not below 5 %.
#   dob train --config residual_lat_log_smooth --seed K
dob:
  name: residual_lat_log_smooth
  algo: ppo
  seed: 0
  description: residual_lat_log with 4x its action-rate cost and log_std_init -2 (measured, not shipped)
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
