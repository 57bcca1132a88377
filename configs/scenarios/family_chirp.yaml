# Held-out family CHIRP: a reference sweeping 0.25 Hz up to 1-1.5 Hz over the episode and a
# disturbance sweeping 1-2 Hz up to 8-12 Hz (linear or logarithmic). No line stays put, so
# no internal-model mode can sit on it. Sensors, slopes and backlash as test.yaml.
description: held-out family, chirp reference and chirp disturbance
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  reference:
    amplitude: 0.0
    chirp: {amplitude: 0.5, f0_hz: 0.25, f1_hz: 1.5, start: 0.0, duration: 4.0, method: linear}
  disturbance:
    amplitude: 0.0
    chirp: {amplitude: 1.0, f0_hz: 1.0, f1_hz: 12.0, start: 0.0, duration: 4.0, method: linear}
uniform:
  plant.K_N: [0.25, 1.75]
  reference.chirp.amplitude: [0.3, 0.7]
  reference.chirp.f1_hz: [1.0, 1.5]
  reference.chirp.phase: [0.0, 6.283185307179586]
  disturbance.chirp.amplitude: [0.5, 1.2]
  disturbance.chirp.f0_hz: [1.0, 2.0]
  disturbance.chirp.f1_hz: [8.0, 12.0]
  disturbance.chirp.phase: [0.0, 6.283185307179586]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
choice:
  reference.chirp.method: [linear, log]
  disturbance.chirp.method: [linear, log]
  backlash.enabled: [true]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
