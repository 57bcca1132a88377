# residual with a Lipschitz bound by construction (issue 22, a small-gain proof): the
# shipped residual's recipe, with every layer of the actor's mean network projected after each
# optimizer step so that the layer-norm bound dob certify reports is <= dob.lipschitz_bound
# (agents/spectral.py). 0.02 N m per normalized unit: the shipped residual's certificate
# measures ||H||inf of the base's lifted loop, seen through its observation normalization,
# at 31.6-35.0 over its 10 seeds (agents/models/residual/certificate), so 0.02 x 35.0 = 0.70
# leaves a 30 % margin for another run's normalization statistics. Not shipped as models.
#   dob train --config residual_lipschitz --seed K
dob:
  name: residual_lipschitz
  algo: ppo
  seed: 0
  description: residual with the actor's Lipschitz bound <= 0.02 N m per normalized unit by construction (small gain)
  lipschitz_bound: 0.02     # N m per normalized observation unit (agents/spectral.py)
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
