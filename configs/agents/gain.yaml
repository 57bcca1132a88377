# The shipped learned gain agent: PPO mapping the designer's context to observer poles.
#   dob train --config gain --seed K        (K = 0..4 for the benchmark's five seeds)
# dob_env/ObserverGainTuning-v0 is a contextual bandit: reset shows the context (raw
# physical values, normalized here by VecNormalize), the one step takes a pole-map action
# in [-1, 1]^5 and returns -RMS e of a 4 s episode. Every step ends every episode, so
# gamma and gae_lambda do nothing (the advantage is r - V(context)); n_steps is small.
dob:
  name: gain
  algo: ppo
  seed: 0
  description: PPO map from the designer's context to observer poles (gain env)
  env_kwargs:
    scenario: train
    divergence_penalty: 1.0  # training reward only (every agent is compared at the default 10):
                             # -10 outliers wrecked the value baseline (explained variance < 0)
    metrics: false           # the Table 1 norms cost 5-7 ms per episode; the reward needs none
  eval:                      # validation draws of the training distribution for model selection:
    scenario: train          # seeds 200000+, so the benchmark's held-out train draws (seeds
    episodes: 64             # 100000+) stay unseen by the selection too
    seed: 200000
    every: 32000
    settle: 1.0
dob_env/ObserverGainTuning-v0:
  n_envs: 32
  n_timesteps: 320000        # about 8-9 min on one core of a loaded 2-core machine
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}   # one-step episodes: the return is r, divided
                                                    # by its running std (value baseline)
  frame_stack: 1
  n_steps: 8                 # 256 episodes per update
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 1.0
  learning_rate: 1.0e-3
  target_kl: 0.03            # the policy's std shrinks; keep the steps of the late updates small
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [64, 64], log_std_init: -0.7}
