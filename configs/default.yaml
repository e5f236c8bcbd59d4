# The embedded default: the whole study at reduced scale (the chain runs in at most 10 minutes
# on 2 cores, and nbval re-executes it in CI). Omitted keys take the defaults of
# prefstudy/config.py.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
training:
  batch_sizes: [256]
  learning_rates: [0.003, 0.01]
  max_epochs: 4
