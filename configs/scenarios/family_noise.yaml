# Held-out family NOISE: the test reference with a band-limited colored-noise disturbance
# torque (Butterworth low-pass of seeded white noise; the seed is drawn from the episode's
# generator). Sensors, slopes and backlash as test.yaml.
description: held-out family, colored-noise disturbance
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  disturbance:
    amplitude: 0.0
    noise: {rms: 0.5, bandwidth_hz: 5.0, order: 2, seed: 0}
uniform:
  plant.K_N: [0.25, 1.75]
  reference.amplitude: [0.5, 1.0471975511965976]
  reference.freq_hz: [0.75, 1.5]
  reference.phase: [0.0, 6.283185307179586]
  disturbance.noise.rms: [0.2, 0.8]
  disturbance.noise.bandwidth_hz: [2.0, 12.0]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
  disturbance.noise.seed: [0, 2147483647]
choice:
  backlash.enabled: [true]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
