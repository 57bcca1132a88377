# Off-policy alternative: SAC adding a correction on top of the 2-DOF design.
#   dob train --config residual_sac --seed K
dob:
  name: residual_sac
  algo: sac
  seed: 0
  description: SAC correction on top of two-dof (nlp_robust DOB + reference feedforward)
  env_kwargs:
    scenario: train
    base: two-dof
    action_scale: 1.0
  eval: {scenario: train, episodes: 32, seed: 100000, every: 100000, settle: 1.0}
dob_env/BacklashPendulumResidual-v1:
  n_envs: 16
  n_timesteps: 600000
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.98
  tau: 0.005
  learning_rate: 3.0e-4
  policy_kwargs: {net_arch: [128, 128], log_std_init: -2.0}
