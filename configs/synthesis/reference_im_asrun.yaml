# reference_im.yaml with the sampled (24b) required on the loop as it runs as well
# (`sampled.wu_t_model: both`): on SampledLoop(gravity=True), gravity and the sampled
# feedback linearization (32) linearized, the slope's uncertainty multiplying the whole
# command, beside the sampled design model. im_schedule keeps the latter (0.999) and breaks
# the former (1.008, near 4 Hz, at every grid point). Repaired from im_schedule's gains:
# `dob synth --config configs/synthesis/reference_im_asrun.yaml --schedule 0.5:2.0:0.125
#  --warm-start im_schedule --fallback nlp_robust_sampled_asrun
#  --save configs/designs/im_schedule_asrun.yaml` (make designs). Below 0.5 Hz no gain was
# found: at 0.25 and 0.375 Hz the (K_N, delay) corner (1.75, 3) and the as-run (24b) conflict.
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
exo:                        # (35)-(36) plus the reference mode
  integrator_order: 1
  integrator_amplitude: 100.0
  modes:
    - {omega: 31.41592653589793, zeta: 0.002, amplitude: 500.0}   # 5 Hz, the paper's
    - {omega: 4.71238898038469, zeta: 0.0, amplitude: 500.0}       # the reference (0.75 Hz)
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
initial_poles: [-8.0, -12.0, -18.0, -24.0, -34.0, -40.0, -50.0]   # L0's poles and two more
# |lambda| <= 2 pi * 32 Hz: with the reference mode no gain inside 2 pi * 20 keeps (24b)
# (the nlp, global and nonsmooth methods all stop near ||Wu T|| = 1.075); at 2 pi * 28 the
# sampled (24b) fails (1.0066 at 0.75 Hz), at 2 pi * 32 it holds (0.999).
max_pole_magnitude: 201.06192982974676
sampled:                    # (24b) also on the 1 kHz sampled loop, as two-dof:im runs it
  dt: 0.001
  observer_hold: foh        # the observer's exact first-order-hold form (model/discrete.py)
  w_hat_lookahead: 0.0005   # estimate read half a sample ahead, the middle of the hold
  # stable as it runs (gravity, sampled feedback linearization) at the corners of the
  # uncertainty set and of the envs' sensor delays (0-3 samples): without these, K_N > 1.6
  # with a 3 ms delay is unstable and diverged in 1 of 50 test episodes
  stability: [[1.75, 3], [0.25, 3], [1.75, 0], [0.25, 0]]
  stability_margin: 0.0002
  wu_t_model: both        # the sampled (24b) on the design model AND on the loop as it runs
solver:
  starts: 4                 # L0 + 3 seeded random starts (plus the previous grid point's design)
  seed: 0
  max_iterations: 300
  max_exchange: 6
  refine: 3
  band_points: 160
  wide_points: 700
  wide_range_rad_s: [0.01, 100000.0]
  wu_t_margin: 0.001        # design for ||Wu T|| <= 0.999 so that (24b) is strict
  pole_margin: 0.001         # the reference mode makes clustered roots move more (up to ~4e-4)
  pole_cap: 6283.185307179586
  ftol: 1.0e-10
