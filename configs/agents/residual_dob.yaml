# PPO learning the whole residual on top of the DOB loop alone (no feedforward under it).
#   dob train --config residual_dob --seed K
dob:
  name: residual_dob
  algo: ppo
  seed: 0
  description: PPO residual on top of the DOB alone (nlp_robust)
  env_kwargs:
    scenario: train
    base: dob
    action_scale: 2.5        # N m per unit action; the total residual stays within 5 N m
  eval: {scenario: train, episodes: 32, seed: 100000, every: 250000, settle: 1.0}
dob_env/BacklashPendulumResidual-v1:
  n_envs: 16
  n_timesteps: 2500000
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  n_steps: 256
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
