# Robustness (notebook 06): the default study with the paper's literal two-option Boltzmann
# users (never "no preference" under noise; their own fitted kappa), and the compositional
# model — which assumes the three-outcome model — trained and evaluated on them.
# `make reproduce` runs it up to notebook 05.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
users:
  choice_model: boltzmann_two
training:
  models: [compositional_single_10, compositional_single_1, compositional_single_0.5]
  batch_sizes: [256]
  learning_rates: [0.01]
  max_epochs: 6
