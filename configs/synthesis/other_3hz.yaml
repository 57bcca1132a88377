# A problem that is NOT the paper's, to show that nothing in the synthesis is tuned to the
# paper's numbers: the structural vibration is at 3 Hz instead of 5 Hz (internal model and
# the weight's notch move with it), the objective band is [0.1, 5] Hz instead of [0.1, 8] Hz,
# and the observer poles are bounded by |lambda| <= 2 pi 60 rad/s.
# Run every method with `dob synth --config configs/synthesis/other_3hz.yaml --method all`.
# Measured (benchmarks/bench_synthesis_methods.py, nlp with 8 starts): at this problem no
# design with ||Wu T|| < 1 was found for |lambda| <= 2 pi 20.1, 2 pi 35.1 or 2 pi 50 rad/s; 2 pi 60
# does have one. Unlike the paper's problem, none of the feasible designs keeps the 1 kHz
# sampled loop stable for every K_N (dob_env.synthesis.sampled_spectral_radius = 1.0034 at
# 2 pi 60 rad/s and more above): this bound is about bandwidth, not a 1 kHz implementation.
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
    - {omega: 18.84955592153876, zeta: 0.002, amplitude: 500.0}   # 3 Hz (paper: 5 Hz)
weight:                     # (37) with its notch at the 3 Hz mode
  gain: 0.5
  zero: 12.566370614359172  # 2 (2 pi) rad/s
  pole: 0.5
  omega: 18.84955592153876  # 3 (2 pi) rad/s
  zeta: 0.002
  num_damping: 0.8
  den_damping: 1.5
band_hz: [0.1, 5.0]         # objective band of (38) (paper: [0.1, 8])
gamma: 2.0                  # (24c)
sigma_s: 8.0                # (24d)
initial_poles: [-8.0, -12.0, -18.0, -24.0, -34.0]   # L0 of §5 by pole placement
max_pole_magnitude: 376.99111843077515   # 2 pi 60 rad/s
solver:
  starts: 40                # L0 + 39 seeded random starts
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
