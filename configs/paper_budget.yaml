# The paper's scale on a budget (issue 11): the dataset of configs/paper.yaml (M = 2,627,664),
# the paper's architecture and our compositional one (noise-free distribution targets), ONE grid
# point and ONE epoch, so that the
# whole of it trains in about 90 minutes on a 2-core machine. Budgeted: the paper trains up to
# 50 epochs over a 3 x 3 grid. Train it with: python -m prefstudy sweep --config configs/paper_budget.yaml
seed: 0
episodes:
  count: 8
  seed: 0
planner:
  top_k: 8
  workers: 2
dataset:
  examples: 2627664
training:
  embedding: 64
  hidden: 128
  choice_embedding: 16
  mlp: 512
  batch_sizes: [1024]
  learning_rates: [0.003]
  max_epochs: 1
  # one evaluation per 5% of the epoch; whole query sequences per batch share the first layer
  sampling: sequences
  parallel: 2
  threads: 1
  models: [distribution_none, compositional_distribution_none]
