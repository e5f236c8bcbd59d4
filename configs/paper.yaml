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
