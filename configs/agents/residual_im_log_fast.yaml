# residual_im_log's recipe (the same reward, mixture, network, PPO hyperparameters and
# 2.5 M steps) on 128 sub-envs of 32 steps per rollout instead of 16 of 256: the same 4096
# samples per rollout, the same minibatches (1024) and epochs (5), so the same number of
# updates; every env step and policy call is batched 8x wider. python -m
# benchmarks.bench_training measures its speed against residual_im_log's in one run.
# Measured on the config's own validation draws (32 of the mixture, seeds 100000+):
# seeds 0 and 1 best 0.002876 and 0.002967 against 0.002783-0.002924 for the five shipped
# residual_im_log seeds. 256 sub-envs of 16 steps learned slower (0.0179 at 750 k against
# 0.0141), and cutting the first episodes to stagger the sub-envs (stagger_starts: true)
# did not help either layout by 750 k steps (README, Training speed).
#   dob train --config residual_im_log_fast --seed K
dob:
  name: residual_im_log_fast
  algo: ppo
  seed: 0
  description: residual_im_log on 128 sub-envs (the same updates, batched wider)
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
