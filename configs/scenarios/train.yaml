# Randomized TRAINING distribution of the Gymnasium envs (dob_env.sim.randomization).
# Around Case II, with realistic sensors switched on. Every draw comes from the env's
# self.np_random. The held-out test distribution (test.yaml) differs on purpose.
description: training distribution around Case II, sensors on
base: case2
overrides:
  duration: 4.0
  start: reference     # on the reference: the error measures rejection, not the start-up
  sensor: {noise_std: 0.0005, quantization: 0.0015339807878856412, delay_steps: 1}   # 4096-count encoder
uniform:
  plant.K_N: [0.25, 1.75]              # the whole uncertainty set |delta_K| <= 1 of (30)
  disturbance.amplitude: [0.0, 1.5]    # N m
  disturbance.freq_hz: [3.0, 7.0]      # around the internal model's 5 Hz, and away from it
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
backlash_width: [0.0, 0.4]             # Delta1 - Delta2
backlash_asymmetry: [-0.5, 0.5]        # (Delta1 + Delta2) / (Delta1 - Delta2)
