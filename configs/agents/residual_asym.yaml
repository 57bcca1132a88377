# An asymmetric actor-critic on the strongest classical base (an experiment, issue 22): PPO
# whose value function also reads the simulator truth of privileged: true (true angle, rate
# and error, the disturbance torque, delta_K, the backlash width, the disturbance frequency;
# not the delay, which the observation has no entry for), while the actor reads only the 11
# measurable entries (agents/asymmetric.py: the privileged entries are masked to zero before
# its first layer). Otherwise residual_lat_log's recipe on two-dof:im+lat:asrun
# (controller: im_schedule_asrun); its control is that recipe without the two keys.
#   dob train --config residual_asym --seed K
dob:
  name: residual_asym
  algo: ppo
  seed: 0
  description: PPO correction on top of two-dof:im+lat:asrun, the critic sees simulator truth
  checkpoint_every: 500000   # a checkpoint of 128 sub-envs is about 35 MB
  asymmetric_critic: true   # the value function reads the privileged entries, the actor not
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
    privileged: true         # simulator truth appended: the critic's alone
  eval:                      # held-out draws of the training mixture (seeds 100000+)
    scenario: train_families_sensors
    episodes: 32
    seed: 100000
    every: 250000
    settle: 1.0
dob_env/BacklashPendulumResidual-v1:
  n_envs: 128
  n_timesteps: 2500000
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
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
