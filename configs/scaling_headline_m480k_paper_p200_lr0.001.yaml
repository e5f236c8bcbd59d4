# Scaling study (issue 23, README "Against the paper"): the paper's architecture (concat) and the
# compositional one, split: pairs unless named headline, noise-free targets (distribution_none),
# single targets (single_none). Outside `make reproduce`; trained with
#   python -m prefstudy sweep --config configs/scaling_headline_m480k_paper_p200_lr0.001.yaml --to 05 --cell-timeout 7200
# and collected by `python -m prefstudy scaling` into figures/scaling/.
# M = 480,000 examples under the headline split, paper sizes, patience 200 evaluations (10 epochs), learning rate
# 0.001 (the middle of the paper-scale grid of configs/paper.yaml). At most 6 epochs, not 20: a compute budget, as at
# configs/scaling_m480k_paper_p200_lr0.001.yaml; at M = 120,000 validation loss was least after half an epoch, and
# 6 epochs here are 48 times those steps. The patience never ends a run; the state kept is the one of least
# validation loss within the budget.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
dataset:
  examples: 480000
training:
  models: [distribution_none, single_none]  # the compositional model is insensitive to the learning rate here (0.912 vs 0.913)
  embedding: 64
  hidden: 128
  choice_embedding: 16
  mlp: 512
  batch_sizes: [256]
  learning_rates: [0.001]
  max_epochs: 6
  patience: 200
