# residual_im with an action-rate cost that binds: 2.0 per (N m)^2 of change per step, ten
# times residual_im.yaml's 0.2, where the rate term was about 4 % of the tracking term and
# the correction kept 12.5 % of its power above 10 Hz. Everything else is residual_im's.
#   dob train --config residual_im_smooth --seed K        (K = 0..4)
dob:
  name: residual_im_smooth
  algo: ppo
  seed: 0
  description: residual_im with a binding action-rate cost (2.0 per (N m)^2 per step)
  env_kwargs:
    scenario: train_families
    base: two-dof
    controller: im_schedule
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 2.0    # per (N m)^2 of change per step; residual_im.yaml: 0.2
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families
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
