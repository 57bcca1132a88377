# resolved by dob train from configs/agents/residual_lstm.yaml
dob:
  name: residual_lstm
  algo: recurrent_ppo
  seed: 2
  description: RecurrentPPO (LSTM) correction on top of two-dof, with memory
  env_kwargs:
    scenario: train_mix
    base: two-dof
    action_scale: 1.0
  eval:
    scenario: train
    episodes: 32
    seed: 100000
    every: 200000
    settle: 1.0
  checkpoint_every: 100000
  keep_checkpoints: 2
dob_env/BacklashPendulumResidual-v1:
  n_envs: 16
  n_timesteps: 1200000
  policy: MlpLstmPolicy
  frame_stack: 1
  normalize:
    norm_obs: true
    norm_reward: true
  policy_kwargs:
    net_arch:
    - 128
    lstm_hidden_size: 64
    enable_critic_lstm: false
    log_std_init: -1.0
  n_steps: 256
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
