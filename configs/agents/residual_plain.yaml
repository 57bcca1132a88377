# Ablation of the shipped `residual` agent: the same PPO config trained on train.yaml, whose
# disturbance frequency is uniform in [3, 7] Hz (residual trains on train_mix.yaml).
#   dob train --config residual_plain --seed K
# RL Zoo's format: the env section is a hyperparameter file for rl_zoo3.train --conf-file;
# the dob section holds what RL Zoo has no key for (its env kwargs go on --env-kwargs).
dob:
  name: residual_plain
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof, trained on train.yaml (the ablation of residual)
  env_kwargs:
    scenario: train
    base: two-dof
    action_scale: 1.0        # N m per unit action (the total residual stays within 5 N m)
  eval:                      # held-out draws of the training distribution (seeds 100000+)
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
