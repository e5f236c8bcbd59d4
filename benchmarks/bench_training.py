"""Training speed: de-duplicated vs naive trajectory encoding, and examples per second.

    python benchmarks/bench_training.py [pool.json]

Uses the default run's pool (data/default/02_trajectory_pool/trajectory_pool.json; run
`make reproduce` or `python -m prefstudy run --config configs/default.yaml --to 02` first).
1. One training step (forward + backward) at batch size 256, encoding each distinct
   trajectory of the batch once vs every query trajectory separately; prints both times,
   the ratio and the loss difference.
2. Training examples per second at the default and the paper architecture (2 threads).
3. Shared per-sequence computation at the paper's scale, on real batches: `training.sampling:
   sequences` at batch 1024 (64 sequences x 16 preferences, every preference of the train split
   answering each sequence) from the default run's data (pool of 206) and the paper_budget
   run's if it exists (pool of 802; `python -m prefstudy run --config configs/paper_budget.yaml --to 04`).
   For the paper architecture: the first layer's trajectory block once per sequence
   (``forward_shared``) vs per example (``forward``), the ratio, and the bound on any exact
   sharing: both must run the BiLSTM forward and backward over the batch's distinct
   trajectories, so the ratio cannot exceed step(forward) / step(encoder alone). The same
   bound for the compositional architecture, and how many examples of a batch have identical
   inputs (what merging them could save).
"""

import sys
import time
from pathlib import Path

import numpy as np
import torch

from prefstudy.chain.notebook import open_study
from prefstudy.core.config import load_config
from prefstudy.learning.model import head_losses, pool_tensors
from prefstudy.learning.train import BatchPlan, build_model
from prefstudy.learning.training_stage import ModelSpec, split_examples
from prefstudy.planning.pool import load_pool
from prefstudy.planning.preferences import preference_space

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


def encoder_time(model, pool, ids, repeats):
    """Median seconds of the BiLSTM's forward and backward over trajectories ``ids`` alone."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.encoder(pool, ids).sum().backward()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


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
    shared_computation()


def shared_computation() -> None:
    for name in ("default", "paper_budget"):
        if Path(f"data/{name}/04_targets_and_baselines/manifest.json").exists():
            shared_computation_on(name)


def shared_computation_on(name: str) -> None:
    study = open_study(f"configs/{name}.yaml", {})
    space = preference_space(study)
    data = Path("data") / name
    pool = pool_tensors(load_pool(data / "02_trajectory_pool" / "trajectory_pool.json").trajectories, with_state=False)
    paper = load_config("configs/paper.yaml")
    for architecture in ("concat", "compositional"):
        spec = ModelSpec.parse(f"{architecture}_distribution_none")
        train = split_examples(data / "03_simulated_users", data / "04_targets_and_baselines", "train", spec, space, study)
        plan = BatchPlan(train, 1024, "sequences")
        perm = np.random.default_rng(0).permutation(plan.units)
        index = plan.batch(perm, 0)
        queries, choices, targets = train.batch(index, "cpu")
        distinct = len(np.unique(np.concatenate([np.asarray(train.sequence[index])[:, None], choices.numpy()], axis=1), axis=0))
        torch.manual_seed(0)
        model = build_model(paper, space.head_sizes, pool, architecture)
        trajectories = torch.unique(queries)
        batch_data = (queries, choices, targets)
        per_example, per_example_loss = step_time(model, model.forward, pool, batch_data, 5)
        encoder = encoder_time(model, pool, trajectories, 5)
        line = (f"{architecture} (paper sizes), {name} data, batch {len(index)} = {len(np.unique(train.sequence[index]))} sequences, "
                f"{len(trajectories)} distinct trajectories, {distinct} distinct inputs: per example {len(index) / per_example:,.0f} examples/s")
        if architecture == "concat":
            shared, shared_loss = step_time(model, model.forward_shared, pool, batch_data, 5)
            line += (f", shared first layer {len(index) / shared:,.0f} examples/s, ratio {per_example / shared:.1f}x "
                     f"(|loss difference| {abs(per_example_loss - shared_loss):.1e})")
        print(line + f"; BiLSTM alone {encoder * 1e3:.0f} of {per_example * 1e3:.0f} ms per step: "
              f"any exact sharing is at most {per_example / encoder:.1f}x")


if __name__ == "__main__":
    main()
