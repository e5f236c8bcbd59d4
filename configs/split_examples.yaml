# A third reading of the paper's split, as a diagnosis (notebook 06, issue 23): split: examples.
# One grid of query sequences answered by every preference, its examples assigned to
# train/val/test at random, so the same sequence (and, where answers coincide, the same
# example) occurs in training and in test. Not the paper's stated split: it measures how much
# of the paper's numbers a leaky split could explain. The default study otherwise (the same
# numbers of sequences as the other readings, kappa fitted on the headline split's examples).
# `make reproduce` runs it up to notebook 05.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
dataset:
  split: examples
training:
  # the paper's 11 models (architecture concat)
  models: [single_none, single_10, single_1, single_0.5, distribution_none, distribution_10, distribution_1, distribution_0.5,
           noisy_distribution_10, noisy_distribution_1, noisy_distribution_0.5]
  batch_sizes: [256]
  learning_rates: [0.01]
  max_epochs: 6
