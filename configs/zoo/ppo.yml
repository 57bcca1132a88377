# RL Zoo hyperparameters (PPO) for the dob-env envs, keyed by env id:
#   python -m rl_zoo3.train --algo ppo --env dob_env/BacklashPendulumResidual-v1 \
#       --gym-packages dob_env --conf-file configs/zoo/ppo.yml -f logs/ --num-threads 1
# --num-threads 1 as dob train runs (torch.set_num_threads(1)): with torch's default of
# one thread per core, its threads spin against each other and the env on a busy machine
# and the small MLP's forward passes dominate (several times slower than dob train;
# python -m benchmarks.bench_zoo measures both); a file of hyperparameters cannot set it.
#   python -m rl_zoo3.enjoy --algo ppo --env dob_env/BacklashPendulumResidual-v1 \
#       --gym-packages dob_env -f logs/ --exp-id 1 --no-render
# Each entry is the env section of configs/agents/<name>.yaml with that file's
# dob.env_kwargs as RL Zoo's env_kwargs (RL Zoo ignores a dob: section, so the agents'
# files given to it as they are would train on the env's defaults). Everything is plain
# YAML: policy_kwargs and normalize are mappings, never strings for RL Zoo to evaluate.

# configs/agents/residual.yaml: PPO correction on top of two-dof:im+lat:asrun (the strongest
# classical row), log tracking reward, signal families and sensors
dob_env/BacklashPendulumResidual-v1:
  env_kwargs: {scenario: train_families_sensors, base: two-dof, controller: im_schedule_asrun,
               observer_hold: foh, w_hat_lookahead: 0.0005, inverse_in_observer: false,
               action_scale: 0.5, action_rate_cost: 100.0, action_cost: 5.0,
               tracking_reward: log, e_floor: 0.001, reference_lag: nominal}
  n_envs: 128
  n_timesteps: 1000000
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  frame_stack: 1
  n_steps: 32
  batch_size: 1024
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [128, 128], log_std_init: -2.0}

# configs/agents/gain.yaml: PPO map from the designer's context to observer poles (a
# contextual bandit: every step ends its episode, so gamma and gae_lambda do nothing)
dob_env/ObserverGainTuning-v0:
  env_kwargs: {scenario: train, divergence_penalty: 1.0, metrics: false}
  n_envs: 32
  n_timesteps: 320000
  policy: MlpPolicy
  normalize: {norm_obs: true, norm_reward: true}
  frame_stack: 1
  n_steps: 8
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 1.0
  learning_rate: 1.0e-3
  target_kl: 0.03
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [64, 64], log_std_init: -0.7}
