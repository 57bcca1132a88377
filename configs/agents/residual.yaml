# The shipped MLP residual agent: PPO adding a correction on top of two-dof:im+lat:asrun, the
# strongest classical row of the bench (agents/registry.py: TwoDofAgent("im_schedule_asrun",
# loop=IM_LAT_LOOP); the env's base with a zero action is that agent, tests/test_residual_star.py).
# residual_lat_log's recipe (log tracking reward, action costs x500, the train_families_sensors
# mixture, PPO 128x128, 128 sub-envs of 32 steps per rollout) on the gains that also keep the
# sampled (24b) on the loop as it runs (im_schedule_asrun), with a smaller initial exploration
# noise (log_std_init -2.0) and 1 M steps instead of 2.5 M, both chosen on the eval section's
# validation draws (agents/models/README.md, residual).
#   dob train --config residual --seed K        (K = 0..9)
# RL Zoo's format: the env section is a hyperparameter file for rl_zoo3.train --conf-file;
# the dob section holds what RL Zoo has no key for (its env kwargs go on --env-kwargs).
dob:
  name: residual
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof:im+lat:asrun (the strongest classical row), log tracking reward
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
    reference_lag: nominal   # with the three above: agents/registry.py IM_LAT_LOOP
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families_sensors
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 128
  n_timesteps: 1000000    # validation: the best score is reached by 0.5 M (agents/models/README.md)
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
  policy_kwargs: {net_arch: [128, 128], log_std_init: -2.0}  # residual_lat_log's -1.0 learns slower
# dob tune --config residual --trials N [--total-timesteps N] [--storage URL]: the search
# space (dotted keys of the section above; each trial trains with the seed above)
tune:
  pruner: median
  startup_trials: 5
  evaluations: 4             # held-out evaluations per trial, reported to the pruner
  params:
    learning_rate: {low: 1.0e-5, high: 1.0e-3, log: true}
    n_steps: {choices: [128, 256, 512]}
    n_epochs: {choices: [3, 5, 10]}
    gamma: {low: 0.95, high: 0.995}
    clip_range: {low: 0.1, high: 0.3}
    policy_kwargs.log_std_init: {low: -2.0, high: 0.0}
    policy_kwargs.net_arch: {choices: [[64, 64], [128, 128], [256, 256]]}
