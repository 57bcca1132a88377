# Held-out family MULTISINE: a two-line reference and a two-line disturbance (one line below
# and one above the internal model's 5 Hz). Sensors, slopes and backlash as test.yaml.
description: held-out family, multisine reference and disturbance
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  reference:
    amplitude: 0.0
    multisine:
      lines: [{amplitude: 0.4, freq_hz: 0.5, phase: 0.0}, {amplitude: 0.2, freq_hz: 1.2, phase: 0.0}]
  disturbance:
    amplitude: 0.0
    multisine:
      lines: [{amplitude: 0.6, freq_hz: 2.5, phase: 0.0}, {amplitude: 0.4, freq_hz: 9.0, phase: 0.0}]
uniform:
  plant.K_N: [0.25, 1.75]
  reference.multisine.lines.0.amplitude: [0.2, 0.5]
  reference.multisine.lines.0.freq_hz: [0.3, 0.7]
  reference.multisine.lines.0.phase: [0.0, 6.283185307179586]
  reference.multisine.lines.1.amplitude: [0.1, 0.3]
  reference.multisine.lines.1.freq_hz: [0.9, 1.5]
  reference.multisine.lines.1.phase: [0.0, 6.283185307179586]
  disturbance.multisine.lines.0.amplitude: [0.3, 1.0]
  disturbance.multisine.lines.0.freq_hz: [1.5, 4.0]
  disturbance.multisine.lines.0.phase: [0.0, 6.283185307179586]
  disturbance.multisine.lines.1.amplitude: [0.2, 0.8]
  disturbance.multisine.lines.1.freq_hz: [6.0, 11.0]
  disturbance.multisine.lines.1.phase: [0.0, 6.283185307179586]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
choice:
  backlash.enabled: [true]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
