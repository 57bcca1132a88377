# Held-out family OOD: ranges outside every training distribution and outside the
# uncertainty set: K_N above its edge (1.75-2.2), disturbances at 0.5 Hz or 14-18 Hz and up
# to 3 N m, references up to 2 Hz, the widest backlash. Divergences here are counted, not a
# failure of a design whose guarantees stop at the edge of the set.
description: held-out family, out of every training range and of the uncertainty set
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.001, quantization: 0.0015339807878856412, delay_steps: 2}
uniform:
  plant.K_N: [1.75, 2.2]
  disturbance.amplitude: [1.5, 3.0]
  disturbance.phase: [0.0, 6.283185307179586]
  reference.amplitude: [0.3, 0.8]
  reference.freq_hz: [1.5, 2.0]
  reference.phase: [0.0, 6.283185307179586]
choice:
  disturbance.freq_hz: [0.5, 14.0, 16.0, 18.0]
  backlash.enabled: [true]
log_uniform:
  sensor.noise_std: [0.0005, 0.004]
integer:
  sensor.delay_steps: [1, 3]
backlash_width: [0.5, 0.7]
backlash_asymmetry: [-0.8, 0.8]
