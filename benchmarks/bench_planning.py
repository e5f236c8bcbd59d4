"""Planning throughput: plans per second for the pool of a config, without the cache.

    python benchmarks/bench_planning.py [configs/default.yaml]

Prints the wall time, SymK runs (ties at the k-th plan need extra runs), plans per second,
and the ratio of parallel (planner.workers) to one worker, measured in the same process.
"""

import sys
import time

from prefstudy.core.config import load_config
from prefstudy.planning.compile import planning_task, study_episodes
from prefstudy.planning.planner import SymKPlanner, solve_all
from prefstudy.planning.preferences import preference_space


class CountingSymK(SymKPlanner):
    runs = 0

    def _run(self, task, k, timeout_s):
        CountingSymK.runs += 1
        return super()._run(task, k, timeout_s)


def main(path: str) -> None:
    config = load_config(path)
    space = preference_space(config)
    tasks = [planning_task(e, space, p, config.planner) for e in study_episodes(config) for p in range(-1, space.size)]
    timings = {}
    for workers in sorted({1, config.planner.workers}):
        CountingSymK.runs = 0
        start = time.perf_counter()
        results = solve_all(tasks, CountingSymK(), config.planner.top_k, config.planner.timeout_s, workers)
        elapsed = time.perf_counter() - start
        plans = sum(len(r.plans) for r in results)
        timings[workers] = elapsed
        print(f"{config.name}: {len(tasks)} problems, k={config.planner.top_k}, workers={workers}: "
              f"{elapsed:.1f} s, {CountingSymK.runs} SymK runs, {plans} plans, {plans / elapsed:.1f} plans/s")
    if len(timings) == 2:
        print(f"speed-up of {config.planner.workers} workers over 1: {timings[1] / timings[config.planner.workers]:.2f}x")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "configs/default.yaml")
