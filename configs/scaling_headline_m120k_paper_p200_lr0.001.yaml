# Scaling study (issue 23, README "Against the paper"): the paper's architecture (concat) and the
# compositional one, split: pairs unless named headline, noise-free targets (distribution_none),
# single targets (single_none). Outside `make reproduce`; trained with
#   python -m prefstudy sweep --config configs/scaling_headline_m120k_paper_p200_lr0.001.yaml --to 05
# and collected by `python -m prefstudy scaling` into figures/scaling/.
# M = 120,000 examples, paper sizes, patience 200 evaluations (10 epochs), at most 20 epochs; learning rate 0.001 (the middle of the paper-scale grid of configs/paper.yaml).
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
  models: [distribution_none, single_none]  # the compositional model is insensitive to the learning rate here (0.912 vs 0.913)
  embedding: 64
  hidden: 128
  choice_embedding: 16
  mlp: 512
  batch_sizes: [256]
  learning_rates: [0.001]
  max_epochs: 20
  patience: 200
