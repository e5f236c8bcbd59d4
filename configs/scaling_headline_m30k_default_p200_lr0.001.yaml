# Scaling study (issue 23, README "Against the paper"): the paper's architecture (concat) and the
# compositional one, split: pairs unless named headline, noise-free targets (distribution_none),
# single targets (single_none). Outside `make reproduce`; trained with
#   python -m prefstudy sweep --config configs/scaling_headline_m30k_default_p200_lr0.001.yaml --to 05
# and collected by `python -m prefstudy scaling` into figures/scaling/.
# M = 30,000 examples, default sizes, patience 200 evaluations (10 epochs), at most 20 epochs; learning rate 0.001; the headline split (whether the default run would gain from this learning rate).
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
dataset:
  examples: 30000
training:
  models: [distribution_none, single_none]  # the compositional model is insensitive to the learning rate here (0.912 vs 0.913)
  batch_sizes: [256]
  learning_rates: [0.001]
  max_epochs: 20
  patience: 200
