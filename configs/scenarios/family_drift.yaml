# Held-out family DRIFT: test.yaml with the actuator slope K_N moving linearly, within the
# episode, from its drawn value to another one, both inside the uncertainty set [0.25, 1.75].
description: held-out family, actuator slope drifting within the uncertainty set
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  drift: {kind: ramp, K_N_end: 1.0, start: 0.0, duration: 4.0}
uniform:
  plant.K_N: [0.25, 1.75]
  drift.K_N_end: [0.25, 1.75]
  disturbance.amplitude: [0.5, 2.0]
  disturbance.damping: [0.0, 0.2]
  disturbance.phase: [0.0, 6.283185307179586]
  reference.amplitude: [0.5, 1.0471975511965976]
  reference.freq_hz: [0.75, 1.5]
  reference.phase: [0.0, 6.283185307179586]
choice:
  disturbance.freq_hz: [1.5, 2.0, 8.0, 10.0]
  backlash.enabled: [true]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
