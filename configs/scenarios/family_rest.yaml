# Held-out family REST (issue 22): a constant reference reached from rest (the pendulum,
# controller and observer start at zero, as in the paper's cases) under a constant load
# torque (a jump at t = 0 to a drawn level). The base's integrator makes it exact at DC,
# so what is left once settled is the sensor's noise and quantization and the backlash.
# 10 s long, as case2: from rest the start-up tail lasts about 4 s (two-dof:im+lat:asrun,
# 8 draws from seed 900000: 1-s RMS 0.002-0.03 rad at [2, 3) s, 0.001-0.004 at [4, 5)), so
# the bench's settled window for it is [5, 10) s, case2's.
# Sensors, slopes and backlash as test.yaml. Held out: in no training mixture, eval
# section or model selection.
description: held-out family, constant reference from rest, constant load
base: case2
overrides:
  duration: 10.0
  start: rest
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
  reference:
    amplitude: 0.0
    hold: 0.3
  disturbance:
    amplitude: 0.0
    steps: {times: [0.0], values: [0.5], transition: 0.0}
uniform:
  plant.K_N: [0.25, 1.75]
  reference.hold: [-0.6, 0.6]
  disturbance.steps.values.0: [-1.5, 1.5]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
choice:
  backlash.enabled: [true]
backlash_width: [0.3, 0.6]
backlash_asymmetry: [-0.8, 0.8]
