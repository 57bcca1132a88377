# paper_robust_sampled.yaml with the sampled (24b) required on the loop as it runs as well
# (`sampled.wu_t_model: both`, SampledLoop(gravity=True)): nlp_robust_sampled keeps it on
# the sampled design model (0.999) and breaks it as run (1.011). The fallback of
# im_schedule_asrun (references without a line in its band). Repaired from
# nlp_robust_sampled: `dob synth --config configs/synthesis/paper_robust_sampled_asrun.yaml
# --warm-start nlp_robust_sampled --save configs/designs/nlp_robust_sampled_asrun.yaml`.
plant:                      # (25), (30), (31)
  m: 0.25
  l: 0.5
  b: 0.001
  k: 0.1
  g: 9.81
  K_N: 1.0
  K_N_nominal: 1.0
  r_K: 0.75
controller:                 # (33): K(s) = 5 (2.5 s + 1) / (0.25 s + 1)
  num: [12.5, 5.0]
  den: [0.25, 1.0]
exo:                        # (35)-(36), A_w row typo fixed in dob_env.model.disturbance
  integrator_order: 1
  integrator_amplitude: 100.0
  modes:
    - {omega: 31.41592653589793, zeta: 0.002, amplitude: 500.0}   # 5 Hz
weight:                     # (37)
  gain: 0.5
  zero: 12.566370614359172  # 2 (2 pi) rad/s
  pole: 0.5
  omega: 31.41592653589793  # omega_w = 5 (2 pi) rad/s
  zeta: 0.002
  num_damping: 0.8
  den_damping: 1.5
band_hz: [0.1, 8.0]         # objective band of (38)
gamma: 2.0                  # (24c)
sigma_s: 8.0                # (24d)
initial_poles: [-8.0, -12.0, -18.0, -24.0, -34.0]   # L0 of §5 by pole placement
# |lambda(A~ - L C~)| <= 2 pi * 20 Hz = 125.7 rad/s (the paper's own L reaches 126.1).
# The 40 Hz bound of paper_implementable.yaml keeps the IDEAL 1 kHz loop stable, but with
# the sensors of the env scenarios (noise, 4096-count encoder, 0-3 ms delay) its design
# diverges in 16/256 training and 29/256 test draws with no residual; at this bound the
# design diverges in none and tracks better than the paper's L (median RMS e 0.080 vs
# 0.084 on train, 0.121 vs 0.130 on test; /work/notes/robust_exp.py style measurement,
# reproduced by tests/test_designs_robust.py). The Gymnasium envs use this design.
max_pole_magnitude: 125.66370614359172
sampled:
  dt: 0.001
  observer_hold: foh
  w_hat_lookahead: 0.0005
  # stable as it runs at the corners of the uncertainty set and of the envs' delays
  stability: [[1.75, 3], [0.25, 3], [1.75, 0], [0.25, 0]]
  stability_margin: 0.0002
  wu_t_model: both        # the sampled (24b) on the design model AND on the loop as it runs
solver:
  starts: 8                 # L0 + 7 seeded random starts
  seed: 0
  max_iterations: 300
  max_exchange: 6
  refine: 3
  band_points: 160
  wide_points: 700
  wide_range_rad_s: [0.01, 100000.0]
  wu_t_margin: 0.001        # design for ||Wu T|| <= 0.999 so that (24b) is strict
  pole_margin: 0.0001
  pole_cap: 6283.185307179586   # 2 pi * 1 kHz: safeguard only, used when max_pole_magnitude is null
  ftol: 1.0e-10
