# resolved by dob train from configs/agents/residual_lstm.yaml
dob:
  name: residual_lstm
  algo: recurrent_ppo
  seed: 1
  description: RecurrentPPO (LSTM) correction on top of two-dof:im+lat:asrun, log
    tracking reward
  env_kwargs:
    scenario: train_families_sensors
    base: two-dof
    controller: im_schedule_asrun
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5
    action_rate_cost: 100.0
    action_cost: 5.0
    tracking_reward: log
    e_floor: 0.001
    reference_lag: nominal
  eval:
    scenario: train_families_sensors
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
  checkpoint_every: 500000
  keep_checkpoints: 2
  stagger_starts: false
  asymmetric_critic: false
dob_env/BacklashPendulumResidual-v1:
  n_envs: 128
  n_timesteps: 1750000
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
  n_steps: 32
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
