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
