# Scaling study (issue 23, README "Against the paper"): the paper's architecture (concat) and the
# compositional one, split: pairs unless named headline, noise-free targets (distribution_none),
# single targets (single_none). Outside `make reproduce`; trained with
#   python -m prefstudy sweep --config configs/scaling_m2628k_default_p60.yaml --to 05
# and collected by `python -m prefstudy scaling` into figures/scaling/.
# M = 2,627,664 examples (the paper's M), default sizes, patience 60 evaluations (3 epochs), at most 6 epochs.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
dataset:
  examples: 2627664
  split: pairs
training:
  models: [distribution_none, single_none, compositional_distribution_none]
  batch_sizes: [256]
  learning_rates: [0.01]
  max_epochs: 6
  patience: 60
