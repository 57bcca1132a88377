# Training family NOISE (for train_families.yaml): the train.yaml reference with a colored-
# noise disturbance torque; the benchmark's family_noise.yaml is held out.
description: training family, colored-noise disturbance
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.0005, quantization: 0.0015339807878856412, delay_steps: 1}
  disturbance:
    amplitude: 0.0
    noise: {rms: 0.4, bandwidth_hz: 5.0, order: 2, seed: 0}
uniform:
  plant.K_N: [0.25, 1.75]
  reference.amplitude: [0.2, 1.0471975511965976]
  reference.freq_hz: [0.25, 1.0]
  reference.phase: [0.0, 6.283185307179586]
  disturbance.noise.rms: [0.1, 0.6]
  disturbance.noise.bandwidth_hz: [2.0, 8.0]
log_uniform:
  sensor.noise_std: [0.0001, 0.002]
integer:
  sensor.delay_steps: [0, 2]
  disturbance.noise.seed: [0, 2147483647]
choice:
  backlash.enabled: [true, true, false]
backlash_width: [0.0, 0.4]
backlash_asymmetry: [-0.5, 0.5]
