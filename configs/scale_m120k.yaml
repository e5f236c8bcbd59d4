# Scale check (README, issue 10): the default study at M = 120000 examples, with the matched
# compositional models at beta 0.5 and 1 only. python -m prefstudy run --config configs/scale_m120k.yaml --to 05
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
dataset:
  examples: 120000
training:
  models: [compositional_single_0.5, compositional_distribution_0.5, compositional_distribution_1]
  batch_sizes: [256]
  learning_rates: [0.01]
  max_epochs: 6
