# A recurrent variant of `residual`: RecurrentPPO (sb3-contrib, an LSTM) adding a correction
# on top of the 2-DOF design, with memory to tell the disturbance's frequency.
#   dob train --config residual_lstm --seed K    (needs the contrib extra)
# RL Zoo's format: the env section is a hyperparameter file for rl_zoo3.train --conf-file;
# the dob section holds what RL Zoo has no key for (its env kwargs go on --env-kwargs).
dob:
  name: residual_lstm
  algo: recurrent_ppo
  seed: 0
  description: RecurrentPPO (LSTM) correction on top of two-dof, with memory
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
    every: 200000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 16
  n_timesteps: 1200000
  policy: MlpLstmPolicy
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
  policy_kwargs: {net_arch: [128], lstm_hidden_size: 64, enable_critic_lstm: false, log_std_init: -1.0}
