"""Active query selection at the paper's pool size: vectorised sessions vs a per-session loop.

    .venv/bin/python benchmarks/bench_active.py

The pool is synthetic with the paper config's shape (8 episodes, 802 trajectories, the test
split's 20% of each episode's pairs, 27 preferences); costs are random in [-3, 3]. Prints the
time of 10,000 sessions x 10 queries by information gain, and the per-session loop's time
extrapolated from 200 sessions, with the ratio.
"""

from __future__ import annotations

import time

import numpy as np

from prefstudy.data.users import ChoiceModel
from prefstudy.evaluation.active import QueryPool, run_sessions, run_sessions_naive, session_users


def paper_sized_pool(seed: int = 0) -> QueryPool:
    rng = np.random.default_rng(seed)
    sizes = np.full(8, 802 // 8) + (np.arange(8) < 802 % 8)
    episode_of = np.repeat(np.arange(8), sizes)
    pairs = []
    for e in range(8):
        ids = np.flatnonzero(episode_of == e)
        i, j = np.triu_indices(len(ids), k=1)
        all_pairs = np.stack([ids[i], ids[j]], axis=1)
        pairs.append(all_pairs[rng.permutation(len(all_pairs))[: len(all_pairs) // 5]])  # the test split's share
    pairs = np.concatenate(pairs)
    return QueryPool(pairs, episode_of[pairs[:, 0]], rng.uniform(-3, 3, size=(802, 27)))


def main() -> None:
    pool = paper_sized_pool()
    choice = ChoiceModel(0.1, 2.0)
    user = pool.likelihood(choice, 1.0)
    true, episode = session_users(np.arange(27), np.arange(8), 10_000, np.random.default_rng(1))
    started = time.perf_counter()
    run_sessions(pool, true, episode, "information_gain", 10, user, user, seed=0)
    fast = time.perf_counter() - started
    few = 200
    started = time.perf_counter()
    run_sessions_naive(pool, true[:few], episode[:few], "information_gain", 10, user, user, seed=0)
    naive = (time.perf_counter() - started) * len(true) / few
    print(f"pool: {len(pool.pairs):,} test pairs in 8 episodes, 27 preferences")
    print(f"vectorised: 10,000 sessions x 10 queries in {fast:.1f} s")
    print(f"per-session loop: {naive:.1f} s (extrapolated from {few} sessions)")
    print(f"speed-up: {naive / fast:.1f}x")


if __name__ == "__main__":
    main()
