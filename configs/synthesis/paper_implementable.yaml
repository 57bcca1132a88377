# Observer-gain synthesis (24)/(38) of El-Shaer & Bajodah §5.1 with an implementability bound
# on the observer poles, for a 1 kHz sampled implementation. Run with
# `dob synth --config configs/synthesis/paper_implementable.yaml`.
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
# |lambda(A~ - L C~)| <= 2 pi * 40 Hz = 251.3 rad/s: |lambda| * dt <= 0.25 at dt = 1 ms
# (sampling 25x faster than the fastest observer mode). Measured with
# dob_env.synthesis.sampled_spectral_radius: designs optimized at this bound keep the
# 1 kHz ZOH loop stable for every K_N in [0.25, 1.75]; bounds >= 350 rad/s do not.
max_pole_magnitude: 251.32741228718345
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
