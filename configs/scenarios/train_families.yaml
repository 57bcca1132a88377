# A training MIXTURE over signal families, for agents that should generalize beyond one
# sine: the sine family of train_mix.yaml (with the DOB's 5 Hz mixed in), steps and load
# steps, and colored noise. The benchmark's chirp, multisine, drift and ood families are
# never seen in training, and its steps and noise families are drawn from other ranges.
description: training mixture over signal families (sine, steps, noise)
families:
  - {distribution: train_mix, weight: 2}
  - {distribution: train_steps, weight: 1}
  - {distribution: train_noise, weight: 1}
