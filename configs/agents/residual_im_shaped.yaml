# residual_im with the correction outside the DOB's known input (residual_in_observer:
# false): the DOB estimates the correction with the disturbance and rejects it at its
# internal model's modes (the reference line, 5 Hz, DC), so the correction acts only through
# 1 - Q, where the base is not exact. Otherwise residual_im.yaml, at half its budget (its
# best held-out models were at 0.75-1.25 M steps).
#   dob train --config residual_im_shaped --seed K        (K = 0..4)
# Measured (seeds 0-1, 30 draws, against two-dof:im on the same draws): case2 1.78e-3 vs
# 1.61e-3, test +2 %, steps +4 %, ood +6 %: the DOB cancels what the correction would gain
# inside its bandwidth as well as what it would lose. Not shipped.
# The env kwargs reproduce two-dof:im's loop (agents/registry.py IM_LOOP). The correction is
# bounded at 0.5 N m per unit action and its rate costs more than residual.yaml's, so that
# a chattering correction does not pay.
dob:
  name: residual_im_shaped
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof:im outside the DOB's known input (shaped by 1 - Q), trained on sine, steps and noise families
  env_kwargs:
    scenario: train_families
    base: two-dof
    controller: im_schedule
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    residual_in_observer: false   # the DOB rejects the correction at its modes
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 0.2    # per (N m)^2 of change per step; residual.yaml: 0.05
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 16
  n_timesteps: 1250000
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
