# CI's smoke run: the whole chain in a few minutes.
seed: 0
episodes:
  count: 1
  seed: 0
planner:
  top_k: 2
  workers: 2
