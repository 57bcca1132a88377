L:
- 2002.150271134782
- 15.42530415949051
- 221.67247755637663
- 242.1960009601227
- 1089.330570621299
realization: tf2ss
source: dob synth --config configs/synthesis/paper_robust_sampled_asrun.yaml --method
  nlp --warm-start nlp_robust_sampled
problem:
  plant:
    m: 0.25
    l: 0.5
    b: 0.001
    k: 0.1
    g: 9.81
    K_N: 1.0
    K_N_nominal: 1.0
    r_K: 0.75
  controller:
    num:
    - 12.5
    - 5.0
    den:
    - 0.25
    - 1.0
  exo:
    integrator_order: 1
    integrator_amplitude: 100.0
    modes:
    - omega: 31.41592653589793
      zeta: 0.002
      amplitude: 500.0
  weight:
    gain: 0.5
    zero: 12.566370614359172
    pole: 0.5
    omega: 31.41592653589793
    zeta: 0.002
    num_damping: 0.8
    den_damping: 1.5
  band_hz:
  - 0.1
  - 8.0
  gamma: 2.0
  sigma_s: 8.0
  initial_poles:
  - -8.0
  - -12.0
  - -18.0
  - -24.0
  - -34.0
  max_pole_magnitude: 125.66370614359172
  sampled:
    dt: 0.001
    observer_hold: foh
    w_hat_lookahead: 0.0005
    stability:
    - - 1.75
      - 3
    - - 0.25
      - 3
    - - 1.75
      - 0
    - - 0.25
      - 0
    stability_margin: 0.0002
    wu_t_model: both
  solver:
    starts: 8
    seed: 0
    max_iterations: 300
    max_exchange: 6
    refine: 3
    band_points: 160
    wide_points: 700
    wide_range_rad_s:
    - 0.01
    - 100000.0
    wu_t_margin: 0.001
    pole_margin: 0.0001
    pole_cap: 6283.185307179586
    ftol: 1.0e-10
metrics:
  wu_t: 0.9958888119542202
  wp_s: 0.8987545504890552
  max_re_eig: -8.959272987184605
  max_abs_eig: 125.65114003971452
  band_objective: 0.6090041519981702
  band_peak_hz: 1.2111415764313307
  cutoff_hz: 23.626493084421604
  q_dc: 0.9999999999999984
  stable: true
  feasible: true
  wu_t_sampled: 0.9966655565394393
  rho_sampled: 0.9995942832559306
  wu_t_sampled_as_run: 0.9990276136428958
notes: 1 starts, best from x0, 1 exchange rounds
