# Held-out family HOLDRAMP (issue 22): the reference holds a level, ramps to another one
# (minimum-jerk corners) and holds again; the load is colored noise (Butterworth low-pass
# of seeded white noise, the seed drawn from the episode's generator) plus a load step (a
# jump). No sine in either. Sensors, slopes and backlash as test.yaml.
# Held out: in no training mixture, eval section or model selection.
description: held-out family, held level and a ramp, colored-noise load and a load step
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  reference:
    amplitude: 0.0
    hold: 0.2
    ramp: {slope: 0.3, start: 1.2, stop: 2.8, corner: 0.3}
  disturbance:
    amplitude: 0.0
    noise: {rms: 0.4, bandwidth_hz: 4.0, order: 2, seed: 0}
    steps: {times: [2.0], values: [0.5], transition: 0.0}
uniform:
  plant.K_N: [0.25, 1.75]
  reference.hold: [-0.4, 0.4]
  reference.ramp.slope: [-0.3, 0.3]
  reference.ramp.start: [1.0, 1.6]
  reference.ramp.stop: [2.4, 3.2]
  disturbance.noise.rms: [0.2, 0.6]
  disturbance.noise.bandwidth_hz: [1.0, 8.0]
  disturbance.steps.times.0: [1.3, 3.3]
  disturbance.steps.values.0: [-1.0, 1.0]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
  disturbance.noise.seed: [0, 2147483647]
choice:
  backlash.enabled: [true]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
