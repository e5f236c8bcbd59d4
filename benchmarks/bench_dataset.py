"""Dataset build time and peak memory at the paper's scale (M = 2,627,664, four noise levels).

    python benchmarks/bench_dataset.py [configs/paper.yaml] [pool costs.npz]

Uses the cost matrix of an existing pool (default: data/default/03_simulated_users/costs.npz)
or, when there is none, a random one of the same shape. Prints seconds, examples per second
and the peak of traced memory, plus the ratio against building the default config's dataset
in the same process.
"""

import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from prefstudy.core.config import load_config
from prefstudy.data.dataset import build_dataset
from prefstudy.data.users import ChoiceModel
from prefstudy.planning.preferences import preference_space


def measure(config, episode_index, costs):
    space = preference_space(config)
    with tempfile.TemporaryDirectory() as tmp:
        tracemalloc.start()
        start = time.perf_counter()
        sizes = build_dataset(Path(tmp), episode_index, costs, space, config, ChoiceModel(config.users.tau))
        elapsed = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    examples = sum(s["examples"] for s in sizes.values())
    per_split = ", ".join(f"{k} {v['examples']:,}" for k, v in sizes.items())
    print(f"{config.name}: M = {examples:,} examples ({per_split}), "
          f"{1 + len(config.users.betas)} noise levels: {elapsed:.2f} s, {examples / elapsed:,.0f} examples/s, "
          f"peak traced memory {peak / 2**30:.2f} GiB")
    return elapsed, examples


def main() -> None:
    paper = load_config(sys.argv[1] if len(sys.argv) > 1 else "configs/paper.yaml")
    costs_path = Path(sys.argv[2] if len(sys.argv) > 2 else "data/default/03_simulated_users/costs.npz")
    if costs_path.is_file():
        costs = np.load(costs_path)["costs"]
        print(f"pool costs from {costs_path}: {costs.shape}")
    else:
        costs = np.round(np.random.default_rng(0).uniform(-3, 3, size=(400, 27)) * 5) / 5
        print("no pool found: random costs of shape (400, 27)")
    episode_index = np.repeat(np.arange(4), -(-len(costs) // 4))[: len(costs)]
    base_time, base_examples = measure(load_config("configs/default.yaml"), episode_index, costs)
    paper_time, paper_examples = measure(paper, episode_index, costs)
    print(f"paper / default: {paper_examples / base_examples:.0f}x the examples in {paper_time / base_time:.0f}x the time")


if __name__ == "__main__":
    main()
