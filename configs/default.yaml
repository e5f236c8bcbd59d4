# The embedded default: the whole study at reduced scale (nbval re-executes it in CI). Omitted
# keys take the defaults of prefstudy/core/config.py (users.kappa: fit, the three-outcome users).
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
training:
  # the paper's 11 models (architecture concat), then ours (ext.)
  models: [single_none, single_10, single_1, single_0.5, distribution_none, distribution_10, distribution_1, distribution_0.5,
           noisy_distribution_10, noisy_distribution_1, noisy_distribution_0.5,
           compositional_single_none, compositional_single_10, compositional_single_1, compositional_single_0.5,
           compositional_distribution_none, compositional_distribution_10, compositional_distribution_1,
           compositional_distribution_0.5, set_distribution_none]
  batch_sizes: [256]
  learning_rates: [0.01]
  max_epochs: 6
  # the set model converges more slowly: 12 epochs reach 0.93 of Bayes-optimal under split: pairs (6: 0.82)
  max_epochs_by_architecture: {set: 12}
