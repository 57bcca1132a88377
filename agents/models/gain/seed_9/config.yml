# resolved by dob train from configs/agents/gain.yaml
dob:
  name: gain
  algo: ppo
  seed: 9
  description: PPO map from the designer's context to observer poles (gain env)
  env_kwargs:
    scenario: train
    divergence_penalty: 1.0
    metrics: false
  eval:
    scenario: train
    episodes: 64
    seed: 200000
    every: 32000
    settle: 1.0
  checkpoint_every: 100000
  keep_checkpoints: 2
  stagger_starts: false
dob_env/ObserverGainTuning-v0:
  n_envs: 32
  n_timesteps: 320000
  policy: MlpPolicy
  frame_stack: 1
  normalize:
    norm_obs: true
    norm_reward: true
  policy_kwargs:
    net_arch:
    - 64
    - 64
    log_std_init: -0.7
  n_steps: 8
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 1.0
  learning_rate: 0.001
  target_kl: 0.03
  clip_range: 0.2
  ent_coef: 0.0
