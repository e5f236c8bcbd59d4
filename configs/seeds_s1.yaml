# Training variance (notebook 06, issue 23): the default study's data, its 11 paper models
# trained again with training seed 1 (initialisation, batch order, validation samples). With
# the default run (seed 0), three seeds per cell. `make reproduce` runs it up to notebook 05.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
training:
  models: [single_none, single_10, single_1, single_0.5, distribution_none, distribution_10, distribution_1, distribution_0.5,
           noisy_distribution_10, noisy_distribution_1, noisy_distribution_0.5]
  batch_sizes: [256]
  learning_rates: [0.01]
  max_epochs: 6
  seed: 1
