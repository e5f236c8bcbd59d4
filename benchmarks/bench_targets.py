"""PMF-target grouping at the paper's scale: seconds per noise level (target: at most 30 s).

    python benchmarks/bench_targets.py [configs/paper.yaml]

Builds the paper-scale training split from random pool costs (400 trajectories), then times
group_ids + pmf_targets for each noise level, and the exact posterior of the test split.
The ratio compares against the default config's split in the same process.
"""

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from prefstudy.core.config import load_config
from prefstudy.data.dataset import build_dataset, load_split
from prefstudy.data.posterior import exact_posterior
from prefstudy.data.targets import group_ids, pmf_targets
from prefstudy.data.users import ChoiceModel
from prefstudy.planning.preferences import preference_space


def measure(config, costs, episode_index):
    space = preference_space(config)
    with tempfile.TemporaryDirectory() as tmp:
        build_dataset(Path(tmp), episode_index, costs, space, config, ChoiceModel(config.users.tau))
        train = load_split(Path(tmp), "train")
        test = load_split(Path(tmp), "test")
        queries = train.example_queries()
        values = space.value_indices[np.asarray(train.example_preference)]
        times = []
        for beta in (None, *config.users.betas):
            start = time.perf_counter()
            group, _ = group_ids(queries, train.choices(beta))
            pmf_targets(group, values, space.head_sizes)
            times.append(time.perf_counter() - start)
        start = time.perf_counter()
        exact_posterior(np.asarray(test.queries), np.asarray(test.example_sequence), test.choices(1.0), costs, 1.0, config.users.tau)
        posterior = time.perf_counter() - start
        print(f"{config.name}: train M = {len(train):,}: PMF targets " + ", ".join(f"{t:.2f} s" for t in times)
              + f" per noise level; exact posterior of {len(test):,} test examples at beta=1: {posterior:.2f} s")
        return sum(times), len(train)


def main() -> None:
    costs = np.round(np.random.default_rng(0).uniform(-3, 3, size=(400, 27)) * 5) / 5
    episode_index = np.repeat(np.arange(4), 100)
    small, m_small = measure(load_config("configs/default.yaml"), costs, episode_index)
    big, m_big = measure(load_config(sys.argv[1] if len(sys.argv) > 1 else "configs/paper.yaml"), costs, episode_index)
    print(f"paper / default: {m_big / m_small:.0f}x the examples in {big / small:.0f}x the time")


if __name__ == "__main__":
    main()
