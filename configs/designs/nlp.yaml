L:
- 4999986.216560359
- 754.2573101603932
- 91717119850.47227
- -18305276614.26943
- 27168994561.81958
realization: tf2ss
source: dob synth --config configs/synthesis/paper.yaml --method nlp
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
  max_pole_magnitude: null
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
  wu_t: 0.9990489380687276
  wp_s: 0.9636558425603711
  max_re_eig: -354.443803211426
  max_abs_eig: 6282.556988649903
  band_objective: 2.2084996516666867e-05
  band_peak_hz: 8.0
  cutoff_hz: 1222.0911854426017
  q_dc: 1.0
  stable: true
  feasible: true
notes: '40 starts, best from random8, 0 exchange rounds; no implementability bound:
  the numerical safeguard |lambda| <= 6283 rad/s (solver.pole_cap) is active, the
  printed problem''s infimum is approached only as the observer poles go to infinity'
