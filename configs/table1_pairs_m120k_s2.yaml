# Table I at the paper's method and scale where it reproduces (notebook 10): all 11 of the
# paper's models under split: pairs at M = 120,000 examples (4,500 training sequences), training
# seed 2. The paper's method: its sizes (64/128/16/512), AdamW, early stopping on a 5% validation
# sample every 5% of an epoch; patience 200 evaluations (the scaling study's validation loss
# showed runs stopping on a plateau at the paper's 60) and learning rate 0.001 (chosen once, on
# validation loss, on distribution_none at the default M: 1.28 against 2.25 at 0.01). Outside
# make reproduce; trained in the background with
#   python -m prefstudy sweep --config configs/table1_pairs_m120k_s2.yaml --to 05
# Batch 256 and lr 0.001 stand after the paper's grid search (Sec. IV-C) on validation loss, run once on
# distribution_none of table1_pairs_m120k_s0 at batch {256, 1024, 4096} x lr {0.0003, 0.001, 0.003}
# (figures/table1_pairs_m120k_s0/grid_distribution_none.csv): 0.734 at 256 / 0.001, the lowest of the
# 9 points; 1024 / 0.001 is cheaper per epoch but worse (0.735), so the smaller batch stays.
seed: 0
episodes:
  count: 4
  seed: 0
planner:
  top_k: 4
  workers: 2
dataset:
  examples: 120000
  split: pairs
training:
  models: [single_none, single_10, single_1, single_0.5, distribution_none, distribution_10, distribution_1, distribution_0.5,
           noisy_distribution_10, noisy_distribution_1, noisy_distribution_0.5]
  embedding: 64
  hidden: 128
  choice_embedding: 16
  mlp: 512
  batch_sizes: [256]
  learning_rates: [0.001]
  max_epochs: 20
  patience: 200
  seed: 2
  checkpoint_every_s: 60  # a checkpoint a minute, not at every evaluation (7% of a run at batch 1024): a resumed run ends the same
