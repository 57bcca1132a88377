# residual_im_sensors with the log tracking reward, -log(1 + mean(e^2)/e_floor^2): every
# doubling of the error costs alike, so the near-exact regime of case2 (2-3 mrad) counts as
# much as the 10-20 mrad of the test draws. The action costs are those of residual_im times
# 500, the ratio of the two tracking terms at the test error level (4.41 / 0.0081 at 9 mrad).
#   dob train --config residual_im_log --seed K        (K = 0..4)
# The env kwargs reproduce two-dof:im's loop (agents/registry.py IM_LOOP). The correction is
# bounded at 0.5 N m per unit action and its rate costs more than residual.yaml's, so that
# a chattering correction does not pay.
dob:
  name: residual_im_log
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof:im, log tracking reward, families and sensors
  env_kwargs:
    scenario: train_families_sensors
    base: two-dof
    controller: im_schedule
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 100.0  # per (N m)^2 of change per step (residual_im: 0.2)
    action_cost: 5.0         # per (N m)^2 (residual_im: the default 0.01)
    tracking_reward: log
    e_floor: 0.001           # rad
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families_sensors
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 16
  n_timesteps: 2500000
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  frame_stack: 1
  n_steps: 256
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
