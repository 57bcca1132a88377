L:
- 2106.126410262379
- 16.03833378864513
- 263.0625217589444
- 244.85301487902416
- 1623.3750836470863
realization: tf2ss
source: dob synth --config configs/synthesis/paper_robust.yaml --method nlp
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
  solver:
    starts: 40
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
  wu_t: 0.999000351009699
  wp_s: 0.8829496497799499
  max_re_eig: -10.164695349951609
  max_abs_eig: 125.65113977297766
  band_objective: 0.5346091313984256
  band_peak_hz: 1.2466556582490833
  cutoff_hz: 23.385995961485694
  q_dc: 1.0
  stable: true
  feasible: true
notes: 40 starts, best from random8, 3 exchange rounds
