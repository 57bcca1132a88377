# residual with a small-gain bound by construction (issue 22, a proof for the loop with the
# policy): the shipped residual's recipe, with every layer of the actor's mean network projected
# (after each optimizer step, and whenever VecNormalize's statistics move) so that
# action_scale x prod ||W_k||_2 x the largest normalization gain 1/std of the loop-driven entries
# <= dob.lipschitz_bound, a Lipschitz bound of the map from the env's observation to the
# correction [N m per observation unit] (agents/spectral.py). dob certify's small-gain product is
# then <= lipschitz_bound x raw_observation_gain, ||H||inf of the base's lifted loop in
# observation units (no normalization; 4.87 on the train_families_sensors operating points,
# dob certify --agent <run> --trust --scenarios train_families_sensors --seed 100000
# --episodes 5): 0.15 x 4.87 = 0.73 < 1, a 27 % margin.
#   dob train --config residual_lipschitz --seed K      (K = 0..9 for the shipped seeds)
dob:
  name: residual_lipschitz
  algo: ppo
  seed: 0
  description: residual with the actor's Lipschitz bound <= 0.15 N m per observation unit by construction (small gain)
  lipschitz_bound: 0.15     # N m per unit of the env's observation (agents/spectral.py)
  checkpoint_every: 500000   # a checkpoint of 128 sub-envs is about 35 MB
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
    reference_lag: nominal   # with the three above: agents/registry.py IM_LAT_LOOP
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families_sensors
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 128
  n_timesteps: 1000000    # validation: the best score is reached by 0.5 M (agents/models/README.md)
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
  policy_kwargs: {net_arch: [128, 128], log_std_init: -2.0}  # residual_lat_log's -1.0 learns slower
