# The shipped learned residual agent: PPO adding a correction on top of the 2-DOF design.
#   dob train --config residual --seed K        (K = 0..4 for the benchmark's five seeds)
# RL Zoo's format: the env section is a hyperparameter file for rl_zoo3.train --conf-file;
# the dob section holds what RL Zoo has no key for (its env kwargs go on --env-kwargs).
dob:
  name: residual
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof (nlp_robust DOB + reference feedforward)
  # train_mix: train.yaml with 27 % of the disturbances at the DOB's design frequency, so that
  # the correction does not degrade the design point (trained on train.yaml alone it lost
  # 20-25 % to two-dof on case2 for one seed in two; see residual_plain.yaml)
  env_kwargs:
    scenario: train_mix
    base: two-dof
    action_scale: 1.0        # N m per unit action (the total residual stays within 5 N m)
  eval:                      # held-out draws of train.yaml (seeds 100000+, never trained on)
    scenario: train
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
