# residual_lat_log's recipe on two-dof:im+lat:asrun (the strongest classical row, ★) with the
# correction shaped so that it cannot act where the base is exact (issue 22): the agent's
# torque passes, at the control rate, the DOB's own 1 - Q(z) of the episode's design (the
# design's 1 - Q(s, L) matched at 10 ms: zero at DC and at the scheduled reference line,
# the damped 5 Hz mode's dip; correction_shaping, dob_env/envs/correction_shaping.py).
# Chosen over `correction_shaping: notch` (0.2 Hz notches at the same lines), and measured
# against its control (this file without correction_shaping), on validation draws only:
# README, Configurations tried. Neither beats the control; not shipped as models.
#   dob train --config residual_shaped --seed K        (K = 0, 1 measured)
dob:
  name: residual_shaped
  algo: ppo
  seed: 0
  description: PPO correction on two-dof:im+lat:asrun, shaped by the DOB's own 1 - Q
  checkpoint_every: 500000   # a checkpoint of 128 sub-envs is about 35 MB
  env_kwargs:
    scenario: train_families_sensors
    base: two-dof
    controller: im_schedule_asrun
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 100.0  # per (N m)^2 of change per step
    action_cost: 5.0         # per (N m)^2
    tracking_reward: log
    e_floor: 0.001           # rad
    reference_lag: nominal   # two-dof:im+lat (agents/registry.py IM_LAT_LOOP)
    correction_shaping: one_minus_q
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
