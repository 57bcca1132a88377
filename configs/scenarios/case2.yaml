# Case II of §5.2.2 (El-Shaer & Bajodah): inverted pendulum (25) WITH a symmetric backlash,
# dead band 0.3 (Delta1 = -Delta2 = 0.15), slope K_N = 0.75 (a 0.25 perturbation of K̄N = 1).
# y_ref = (pi/3) sin(2 pi 0.75 t), T_dist = sin(2 pi 5 t); zero initial state.
# The paper gives no duration: 10 s (7.5 reference periods) is our choice.
plant:
  m: 0.25
  l: 0.5
  b: 0.001
  k: 0.1
  g: 9.81
  K_N: 0.75           # true actuator slope = backlash slope (slopes null below)
  K_N_nominal: 1.0    # K̄N of the nominal model Pn (30)
  r_K: 0.75
backlash:
  enabled: true
  delta1: 0.15
  delta2: -0.15
  slope_up: null      # null = plant.K_N = 0.75
  slope_down: null
disturbance:          # T_dist(t) = amplitude exp(-damping t) sin(2 pi freq_hz t + phase)
  amplitude: 1.0      # N m
  freq_hz: 5.0        # omega_w = 5 (2 pi) rad/s
  damping: 0.0        # exponential decay rate [1/s]; 0 = pure sinusoid as in §5.2
  phase: 0.0
reference:            # y_ref(t) = amplitude sin(2 pi freq_hz t + phase)
  amplitude: 1.0471975511965976   # pi/3 rad
  freq_hz: 0.75
  phase: 0.0
sensor:               # ideal, as in the paper
  noise_std: 0.0
  quantization: 0.0
  delay_steps: 0
controller:           # lead compensator (33): K(s) = 5 (2.5 s + 1)/(0.25 s + 1)
  num: [12.5, 5.0]
  den: [0.25, 1.0]
exo:                  # internal model (35)-(36), second row of A_w read as [0 0 1]
  integrator_order: 1
  integrator_amplitude: 100.0
  modes:
    - omega: 31.41592653589793    # omega_w = 2 pi 5 rad/s
      zeta: 0.002
      amplitude: 500.0
duration: 10.0        # s (our choice; the paper states none)
dt: 0.001             # s, physics and controller sample time
theta_limit: 3.141592653589793    # |theta| beyond this counts as divergence
