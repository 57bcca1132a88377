# Training family IDEAL SENSOR (for train_families_sensors.yaml): train_mix.yaml's sines
# with the sensor of the paper's cases: no noise, no quantization, no delay. residual_im,
# trained only on the 4096-count encoder, doubles case2's settled error (1.96x its base)
# but beats its base (0.80x) on case2 with train.yaml's sensor: the loss is the sensor's.
description: training family, sines with an ideal sensor (noise, quantization, delay 0)
base: case2
overrides:
  duration: 4.0
  start: reference
  sensor: {noise_std: 0.0, quantization: 0.0, delay_steps: 0}
uniform:
  plant.K_N: [0.25, 1.75]
  disturbance.amplitude: [0.0, 1.5]
  disturbance.damping: [0.0, 0.5]
  disturbance.phase: [0.0, 6.283185307179586]
  reference.amplitude: [0.2, 1.0471975511965976]
  reference.freq_hz: [0.25, 1.0]
  reference.phase: [0.0, 6.283185307179586]
choice:
  backlash.enabled: [true, true, false]
  disturbance.freq_hz: [5.0, 5.0, 5.0, 3.0, 3.5, 4.0, 4.5, 5.5, 6.0, 6.5, 7.0]
backlash_width: [0.0, 0.4]
backlash_asymmetry: [-0.5, 0.5]
