# train_families.yaml with a fifth of the draws on an ideal sensor (train_ideal.yaml): the
# other families all use the 4096-count encoder with noise and delay.
description: training mixture over signal families and sensors (sine, steps, noise, ideal)
families:
  - {distribution: train_mix, weight: 2}
  - {distribution: train_steps, weight: 1}
  - {distribution: train_noise, weight: 1}
  - {distribution: train_ideal, weight: 1}
