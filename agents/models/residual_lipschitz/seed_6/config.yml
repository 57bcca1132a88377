# resolved by dob train from configs/agents/residual_lipschitz.yaml
dob:
  name: residual_lipschitz
  algo: ppo
  seed: 6
  description: residual with the actor's Lipschitz bound <= 0.15 N m per observation
    unit by construction (small gain)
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
  checkpoint_every: 0
  keep_checkpoints: 2
  stagger_starts: false
  asymmetric_critic: false
  lipschitz_bound: 0.15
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
