# resolved by dob train from configs/agents/residual.yaml
dob:
  name: residual
  algo: ppo
  seed: 4
  description: PPO correction on top of two-dof:im+lat:asrun (the strongest classical
    row), log tracking reward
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
dob_env/BacklashPendulumResidual-v1:
  n_envs: 128
  n_timesteps: 1000000
  policy: MlpPolicy
  frame_stack: 1
  normalize:
    norm_obs: true
    norm_reward: true
  policy_kwargs:
    net_arch:
    - 128
    - 128
    log_std_init: -2.0
  n_steps: 32
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 0.0003
  clip_range: 0.2
  ent_coef: 0.0
tune:
  params:
    learning_rate:
      low: 1.0e-05
      high: 0.001
      log: true
    n_steps:
      choices:
      - 128
      - 256
      - 512
    n_epochs:
      choices:
      - 3
      - 5
      - 10
    gamma:
      low: 0.95
      high: 0.995
    clip_range:
      low: 0.1
      high: 0.3
    policy_kwargs.log_std_init:
      low: -2.0
      high: 0.0
    policy_kwargs.net_arch:
      choices:
      - - 64
        - 64
      - - 128
        - 128
      - - 256
        - 256
  sampler: tpe
  seed: null
  pruner: median
  startup_trials: 5
  evaluations: 4
