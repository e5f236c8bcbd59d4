# The ablation of notebook 06: the default study with every preference in every split
# (split: pairs), for a few of the models. `make reproduce` runs it up to notebook 05.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
dataset:
  split: pairs
training:
  models: [single_none, distribution_none, single_10, distribution_10]
  batch_sizes: [256]
  learning_rates: [0.003]
  max_epochs: 4
