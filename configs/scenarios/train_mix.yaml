# TRAINING distribution with the nominal design point mixed in: 27 % of the draws put the
# disturbance at the internal model's 5 Hz (where the DOB alone already cancels it), the
# rest on a 0.5 Hz grid over 3-7 Hz, so that a learned correction learns not to degrade the design
# point. Otherwise as train.yaml (which draws the frequency uniformly in [3, 7] Hz).
description: training distribution around Case II with the DOB's design frequency mixed in
base: case2
overrides:
  duration: 4.0
  start: reference     # on the reference: the error measures rejection, not the start-up
  sensor: {noise_std: 0.0005, quantization: 0.0015339807878856412, delay_steps: 1}   # 4096-count encoder
uniform:
  plant.K_N: [0.25, 1.75]              # the whole uncertainty set |delta_K| <= 1 of (30)
  disturbance.amplitude: [0.0, 1.5]    # N m
  disturbance.damping: [0.0, 0.5]      # 1/s
  disturbance.phase: [0.0, 6.283185307179586]
  reference.amplitude: [0.2, 1.0471975511965976]
  reference.freq_hz: [0.25, 1.0]
  reference.phase: [0.0, 6.283185307179586]
log_uniform:
  sensor.noise_std: [0.0001, 0.002]    # rad
integer:
  sensor.delay_steps: [0, 2]           # samples of 1 ms
choice:
  backlash.enabled: [true, true, false]
  disturbance.freq_hz: [5.0, 5.0, 5.0, 3.0, 3.5, 4.0, 4.5, 5.5, 6.0, 6.5, 7.0]
backlash_width: [0.0, 0.4]             # Delta1 - Delta2
backlash_asymmetry: [-0.5, 0.5]        # (Delta1 + Delta2) / (Delta1 - Delta2)
