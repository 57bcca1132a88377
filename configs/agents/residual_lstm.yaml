# A recurrent correction on the strongest classical base: RecurrentPPO (sb3-contrib, an LSTM)
# on top of two-dof:im+lat:asrun (two-dof:im+lat's loop on im_schedule_asrun, whose gains also
# keep the sampled (24b) on the loop as it runs), with residual_lat_log's recipe: log tracking
# reward, its action costs, the train_families_sensors mixture, its validation draws. Memory
# to tell the disturbance's frequency and the sensor. The fast layout: 128 sub-envs of 32
# steps per rollout (4096 samples, minibatches of 1024, 5 epochs, as residual_lat_log).
#   dob train --config residual_lstm --seed K        (K = 0..9; needs the contrib extra)
# RL Zoo's format: the env section is a hyperparameter file for rl_zoo3.train --conf-file;
# the dob section holds what RL Zoo has no key for (its env kwargs go on --env-kwargs).
dob:
  name: residual_lstm
  algo: recurrent_ppo
  seed: 0
  description: RecurrentPPO (LSTM) correction on top of two-dof:im+lat:asrun, log tracking reward
  checkpoint_every: 500000
  env_kwargs:
    scenario: train_families_sensors
    base: two-dof
    controller: im_schedule_asrun
    observer_hold: foh
    w_hat_lookahead: 0.0005
    inverse_in_observer: false
    action_scale: 0.5        # N m per unit action
    action_rate_cost: 100.0  # per (N m)^2 of change per step
    action_cost: 5.0         # per (N m)^2
    tracking_reward: log
    e_floor: 0.001           # rad
    reference_lag: nominal   # two-dof:im+lat:asrun (agents/registry.py IM_LAT_LOOP)
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families_sensors
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 128
  # 1.75 M, not residual_lat_log's 2.5 M: a 2.5 M run of seed 0 took 8.9 min beside other
  # work and its validation score (the eval draws below) stayed within 0.00320-0.00330 from
  # 1.75 M on (best 0.003237 by 1.75 M, 0.003205 by 2.5 M)
  n_timesteps: 1750000
  policy: MlpLstmPolicy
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
  policy_kwargs: {net_arch: [128], lstm_hidden_size: 64, enable_critic_lstm: false, log_std_init: -1.0}
