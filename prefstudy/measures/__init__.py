"""Measures (notebooks 04-06): TPR, AOR and their intervals (:mod:`.metrics`, pure numpy), and the
test split's scoring of any predictor and of the exact baselines (:mod:`.scoring`). Above the
data layer, below learning: training reports validation measures with them."""
