"""Training speed: de-duplicated vs naive trajectory encoding, and examples per second.

    python benchmarks/bench_training.py [pool.json]

Uses the default run's pool (data/default/02_trajectory_pool/trajectory_pool.json; run
`make reproduce` or `python -m prefstudy run --config configs/default.yaml --to 02` first).
1. One training step (forward + backward) at batch size 256, encoding each distinct
   trajectory of the batch once vs every query trajectory separately; prints both times,
   the ratio and the loss difference.
2. Training examples per second at the default and the paper architecture (2 threads).
3. The paper architecture at batch 1024 drawn as the dataset groups examples (64 sequences ×
   16 preferences, every preference of the train split answering each sequence): the first
   layer's trajectory block once per sequence (``forward_shared``) vs per example; the ratio.
"""

import sys
import time

import numpy as np
import torch

from prefstudy.config import load_config
from prefstudy.model import head_losses, pool_tensors
from prefstudy.pool import load_pool
from prefstudy.train import build_model

HEADS = (3, 3, 3)


def batch(rng, n_traj, size, length):
    queries = torch.as_tensor(rng.integers(n_traj, size=(size, length, 2)))
    choices = torch.as_tensor(rng.integers(3, size=(size, length)))
    targets = [torch.softmax(torch.as_tensor(rng.normal(size=(size, k)), dtype=torch.float32), 1) for k in HEADS]
    return queries, choices, targets


def step_time(model, forward, pool, data, repeats):
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    times, losses = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        loss = head_losses(forward(pool, *data[:2]), data[2]).sum()
        optimizer.zero_grad()
        loss.backward()
        times.append(time.perf_counter() - start)
        losses.append(float(loss.detach()))
    return float(np.median(times)), losses[0]


def main() -> None:
    torch.set_num_threads(2)
    torch.use_deterministic_algorithms(True)
    pool_path = sys.argv[1] if len(sys.argv) > 1 else "data/default/02_trajectory_pool/trajectory_pool.json"
    trajectories = load_pool(pool_path).trajectories
    pool = pool_tensors(trajectories, with_state=False)
    rng = np.random.default_rng(0)
    for name in ("default", "paper"):
        config = load_config(f"configs/{name}.yaml")
        torch.manual_seed(0)
        model = build_model(config, HEADS, pool)
        data = batch(rng, len(trajectories), 256, config.dataset.queries)
        fast, fast_loss = step_time(model, model.forward, pool, data, 5)
        naive, naive_loss = step_time(model, model.forward_naive, pool, data, 3)
        print(f"{name} architecture, batch 256, pool of {len(trajectories)}: de-duplicated {fast * 1e3:.1f} ms/step, "
              f"naive {naive * 1e3:.1f} ms/step, ratio {naive / fast:.1f}x, |loss difference| {abs(fast_loss - naive_loss):.2e}")
        size = config.training.batch_sizes[0]
        data = batch(rng, len(trajectories), size, config.dataset.queries)
        per_step, _ = step_time(model, model.forward, pool, data, 10)
        print(f"{name} architecture, batch {size}: {size / per_step:,.0f} training examples/s on 2 threads")
    config = load_config("configs/paper.yaml")
    torch.manual_seed(0)
    model = build_model(config, HEADS, pool)
    sequences = rng.integers(len(trajectories), size=(64, config.dataset.queries, 2))
    queries = torch.as_tensor(np.repeat(sequences, 16, axis=0))
    choices = torch.as_tensor(rng.integers(3, size=(1024, config.dataset.queries)))
    targets = [torch.softmax(torch.as_tensor(rng.normal(size=(1024, k)), dtype=torch.float32), 1) for k in HEADS]
    data = (queries, choices, targets)
    current, current_loss = step_time(model, model.forward, pool, data, 5)
    shared, shared_loss = step_time(model, model.forward_shared, pool, data, 5)
    print(f"paper architecture, batch 1024 of 64 sequences x 16 preferences: per example {1024 / current:,.0f} examples/s, "
          f"shared first layer {1024 / shared:,.0f} examples/s, ratio {current / shared:.1f}x, "
          f"|loss difference| {abs(current_loss - shared_loss):.2e}")


if __name__ == "__main__":
    main()
