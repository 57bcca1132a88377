# residual_im trained on train_families_sensors.yaml: the same mixture plus a fifth of ideal-
# sensor draws, where residual_im (encoder sensors only) loses to its base on case2.
#   dob train --config residual_im_sensors --seed K        (K = 0..4)
# The env kwargs reproduce two-dof:im's loop (agents/registry.py IM_LOOP). The correction is
# bounded at 0.5 N m per unit action and its rate costs more than residual.yaml's, so that
# a chattering correction does not pay.
dob:
  name: residual_im_sensors
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof:im, trained on signal families and sensors
  env_kwargs:
    scenario: train_families_sensors
    base: two-dof
    controller: im_schedule
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 0.2    # per (N m)^2 of change per step; residual.yaml: 0.05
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
