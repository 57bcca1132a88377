# Training family STEPS (for train_families.yaml): reference set-point steps and load steps,
# sensors and ranges as train.yaml; the benchmark's family_steps.yaml is held out (other
# times, wider levels, harder sensors).
description: training family, reference steps and load steps
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.0005, quantization: 0.0015339807878856412, delay_steps: 1}
  reference:
    amplitude: 0.0
    steps: {times: [1.0, 2.5], values: [0.2, -0.1], initial: 0.0, transition: 0.4}
  disturbance:
    amplitude: 0.0
    steps: {times: [1.7, 3.0], values: [0.5, -0.3], transition: 0.0}
uniform:
  plant.K_N: [0.25, 1.75]
  reference.steps.initial: [-0.4, 0.4]
  reference.steps.values.0: [-0.5, 0.5]
  reference.steps.values.1: [-0.5, 0.5]
  reference.steps.transition: [0.3, 0.6]
  disturbance.steps.times.0: [1.2, 2.0]
  disturbance.steps.times.1: [2.4, 3.6]
  disturbance.steps.values.0: [-0.8, 0.8]
  disturbance.steps.values.1: [-0.8, 0.8]
log_uniform:
  sensor.noise_std: [0.0001, 0.002]
integer:
  sensor.delay_steps: [0, 2]
choice:
  backlash.enabled: [true, true, false]
backlash_width: [0.0, 0.4]
backlash_asymmetry: [-0.5, 0.5]
