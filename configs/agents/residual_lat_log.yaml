# residual_im_log's recipe (log tracking reward, action costs x500, the
# train_families_sensors mixture, PPO 128x128, 2.5 M steps) on top of two-dof:im+lat, the
# latency-aware strongest classical design: two-dof:im's loop comparing the measurement with
# the reference delayed by the sensor's datasheet latency (reference_lag: nominal; each
# training family's datasheet is its base scenario's delay, never a draw's). Trained with
# residual_im_log_fast's layout: 128 sub-envs of 32 steps per rollout (the same updates as
# 16 of 256, batched 8x wider).
#   dob train --config residual_lat_log --seed K        (K = 0..9)
dob:
  name: residual_lat_log
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof:im+lat, log tracking reward, families and sensors
  checkpoint_every: 500000   # a checkpoint of 128 sub-envs is about 35 MB
  env_kwargs:
    scenario: train_families_sensors
    base: two-dof
    controller: im_schedule
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 100.0  # per (N m)^2 of change per step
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
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
