# The paper's scale (M = 2,627,664 examples in the dataset of notebook 03).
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
  batch_sizes: [256, 512, 1024]
  learning_rates: [0.0003, 0.001, 0.003]
  max_epochs: 50
  parallel: 1
  threads: 2
  # device: cuda   # to train on a GPU
