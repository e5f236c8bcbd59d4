# CI's smoke run: the whole chain in a few minutes.
seed: 0
episodes:
  count: 1
  seed: 0
planner:
  top_k: 2
  workers: 2
dataset:
  examples: 6000
training:
  embedding: 8
  hidden: 8
  choice_embedding: 4
  mlp: 32
  batch_sizes: [256]
  learning_rates: [0.003]
  max_epochs: 2
  # the paper's 11, and one model of each of our architectures
  models: [single_none, single_10, single_1, single_0.5, distribution_none, distribution_10, distribution_1, distribution_0.5,
           noisy_distribution_10, noisy_distribution_1, noisy_distribution_0.5, compositional_single_1, set_distribution_none]
active:
  sessions_per_beta: 2000
