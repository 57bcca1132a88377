# Held-out family STEPS of the benchmark: reference set-point changes (minimum-jerk
# transitions, so the 2-DOF feedforward has exact derivatives) plus load steps (true jumps
# of the disturbance torque). Sensors, slopes and backlash as test.yaml. Starts on the
# reference (its initial level).
description: held-out family, reference steps and load steps
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  reference:
    amplitude: 0.0
    steps: {times: [0.8, 2.0, 3.0], values: [0.3, -0.2, 0.1], initial: 0.0, transition: 0.3}
  disturbance:
    amplitude: 0.0
    steps: {times: [1.4, 2.6], values: [0.5, -0.3], transition: 0.0}
uniform:
  plant.K_N: [0.25, 1.75]
  reference.steps.initial: [-0.5, 0.5]
  reference.steps.values.0: [-0.6, 0.6]
  reference.steps.values.1: [-0.6, 0.6]
  reference.steps.values.2: [-0.6, 0.6]
  reference.steps.transition: [0.2, 0.5]
  disturbance.steps.times.0: [1.0, 1.8]
  disturbance.steps.times.1: [2.2, 3.4]
  disturbance.steps.values.0: [-1.0, 1.0]
  disturbance.steps.values.1: [-1.0, 1.0]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
choice:
  backlash.enabled: [true]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
