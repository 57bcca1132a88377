# Held-out family TWOLINE (issue 22): a two-line multisine reference, on top of the 5 Hz
# structural vibration a load step (a jump) and a half-sine pulse of torque, and the
# actuator slope K_N drifting linearly within the episode, from its drawn value to another
# one, both inside the uncertainty set [0.25, 1.75]. Sensors and backlash as test.yaml.
# Held out: in no training mixture, eval section or model selection.
description: held-out family, two-line reference, 5 Hz vibration, load step, half-sine pulse, K_N drift
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  reference:
    amplitude: 0.0
    multisine:
      lines: [{amplitude: 0.3, freq_hz: 0.8, phase: 0.0}, {amplitude: 0.1, freq_hz: 2.0, phase: 0.0}]
  disturbance:
    amplitude: 1.0
    freq_hz: 5.0
    damping: 0.0
    steps: {times: [1.5], values: [0.5], transition: 0.0}
    pulse: {amplitude: 1.0, start: 2.5, width: 0.1, shape: half_sine}
  drift: {kind: ramp, K_N_end: 1.0, start: 0.0, duration: 4.0}
uniform:
  plant.K_N: [0.25, 1.75]
  drift.K_N_end: [0.25, 1.75]
  reference.multisine.lines.0.amplitude: [0.2, 0.4]
  reference.multisine.lines.0.freq_hz: [0.6, 1.0]
  reference.multisine.lines.0.phase: [0.0, 6.283185307179586]
  reference.multisine.lines.1.amplitude: [0.05, 0.15]
  reference.multisine.lines.1.freq_hz: [1.6, 2.4]
  reference.multisine.lines.1.phase: [0.0, 6.283185307179586]
  disturbance.amplitude: [0.5, 1.5]
  disturbance.phase: [0.0, 6.283185307179586]
  disturbance.steps.times.0: [1.2, 2.2]
  disturbance.steps.values.0: [-0.8, 0.8]
  disturbance.pulse.amplitude: [-1.5, 1.5]
  disturbance.pulse.start: [2.4, 3.4]
  disturbance.pulse.width: [0.05, 0.2]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
choice:
  backlash.enabled: [true]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
