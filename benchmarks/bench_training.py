"""Training speed at the paper's sizes: today's packed fp32 against the fused encoder and bf16.

    python benchmarks/bench_training.py [--quick] [--default-pool PATH] [--paper-pool PATH]
                                        [--emulated-bf16] [--no-threads]

Prints, in one process, for the paper architecture at the paper's sizes (embedding 64, hidden
128, choice embedding 16, MLP 512; L = 10, three heads of 3) on the default pool (206
trajectories) and on the paper-scale pool (802):

* the machine's matmul peak, measured here: a large fp32 and bf16 ``torch.matmul``;
* examples/s of one training step (forward, backward, AdamW) at batch 1024 for
  - ``packed fp32``: today's path, the packed BiLSTM (``TrajectoryEncoder.forward_packed``),
    per example (``training.sampling: examples``): the baseline of every ratio,
  - ``fused fp32``: the fused encoder, the same function (``TrajectoryEncoder.forward``),
  - ``fused fp32, shared``: with ``training.sampling: sequences`` batches (64 sequences x 16
    preferences) and the first layer once per sequence (``PreferenceNet.forward_shared``),
  - the two fused settings under ``training.precision: bf16``;
  and each one's GFLOP/s (the FLOPs its path executes, counted from the shapes: the LSTM over
  the distinct trajectories' real steps, the trunk per example or per sequence; forward and
  backward = 3x forward) as a fraction of the peak of its precision;
* the same for the compositional architecture;
* 1 model on 2 threads against 2 models on 1 thread each (two processes), fused fp32;
* a paper-scale epoch (1,576,592 train examples) extrapolated from the best setting.

Pools: ``data/default/02_trajectory_pool/trajectory_pool.json`` and
``data/paper_budget/02_trajectory_pool/trajectory_pool.json`` (``python -m prefstudy run
--config configs/paper_budget.yaml --to 02``); a missing pool is replaced by a synthetic one of
the same size and step range, and the line says so. Batches are drawn at random from the pool
(per example: 1024 independent query sequences; by sequence: 64 sequences, each answered 16
times), as the real batches are. Where the CPU has no native bf16 (no AVX512-BF16 or AMX), a
bf16 config is refused by training; the bf16 rows are then skipped unless ``--emulated-bf16``
(bf16 without oneDNN's fused kernels, tens of times slower than fp32).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from prefstudy.core.artifacts import data_root
from prefstudy.core.config import load_config
from prefstudy.learning.model import ENTITIES, PoolTensors, PreferenceNet, head_losses, pool_tensors
from prefstudy.learning.train import bf16_supported, build_model
from prefstudy.planning.kitchen import ACTIONS
from prefstudy.planning.pool import load_pool

HEADS = (3, 3, 3)
BATCH = 1024
SEQUENCES, PER_SEQUENCE = 64, 16  # training.sampling: sequences at batch 1024 under the paper's split
PAPER_EPOCH = 1_576_592
POOLS = {"default": ("default", 206, (9, 21)), "paper-scale": ("paper_budget", 802, (9, 30))}


@dataclass(frozen=True)
class Batch:
    queries: torch.Tensor  # (B, L, 2)
    choices: torch.Tensor  # (B, L)
    targets: list[torch.Tensor]  # N of (B, k)


def load_or_synthesise(path: Path, size: int, steps: tuple[int, int], seed: int = 0) -> tuple[PoolTensors, str]:
    """The pool at ``path``, or a synthetic one of ``size`` trajectories of ``steps`` steps."""
    if path.is_file():
        return pool_tensors(load_pool(path).trajectories, with_state=False), f"{path} ({size_of(path)} trajectories)"
    rng = np.random.default_rng(seed)
    lengths = rng.integers(steps[0], steps[1] + 1, size=size)
    actions = np.zeros((size, steps[1]), np.int64)
    args = np.zeros((size, steps[1], 2), np.int64)
    for i, n in enumerate(lengths):
        actions[i, :n] = rng.integers(1, len(ACTIONS) + 1, size=n)
        args[i, :n] = rng.integers(1, len(ENTITIES), size=(n, 2))
    pool = PoolTensors(torch.as_tensor(actions), torch.as_tensor(args), None, torch.as_tensor(lengths))
    return pool, f"synthetic ({size} trajectories of {steps[0]}-{steps[1]} steps; {path} not found)"


def size_of(path: Path) -> int:
    return len(load_pool(path).trajectories)


def random_batch(rng: np.random.Generator, n_traj: int, queries: int, by_sequence: bool) -> Batch:
    """A batch of 1024 examples: independent sequences, or 64 sequences answered 16 times each."""
    if by_sequence:
        sequences = rng.integers(n_traj, size=(SEQUENCES, queries, 2))
        q = np.repeat(sequences, PER_SEQUENCE, axis=0)
    else:
        q = rng.integers(n_traj, size=(BATCH, queries, 2))
    c = rng.integers(3, size=(BATCH, queries))
    targets = [torch.softmax(torch.as_tensor(rng.normal(size=(BATCH, k)), dtype=torch.float32), 1) for k in HEADS]
    return Batch(torch.as_tensor(q), torch.as_tensor(c), targets)


def matmul_peak(dtype: torch.dtype, n: int, seconds: float) -> float:
    """GFLOP/s of an n x n ``torch.matmul`` in ``dtype`` (the best of repeats within ``seconds``)."""
    a, b = torch.randn(n, n).to(dtype), torch.randn(n, n).to(dtype)
    a @ b
    best, spent = float("inf"), 0.0
    while spent < seconds:
        start = time.perf_counter()
        a @ b
        elapsed = time.perf_counter() - start
        best, spent = min(best, elapsed), spent + elapsed
    return 2 * n**3 / best / 1e9


def step_flops(model: PreferenceNet, pool: PoolTensors, batch: Batch, shared: bool) -> float:
    """FLOPs one training step executes (forward + backward = 3x the forward's matmuls).

    The LSTM: 2 directions x 4H x (E + H) multiply-adds per real step of each distinct
    trajectory; the concat trunk per example, its first layer's trajectory block per sequence
    when ``shared``; the compositional model's feature layer and its (B, L, P) utility
    differences.
    """
    lstm = model.encoder.lstm
    e, h = lstm.input_size, lstm.hidden_size
    steps = float(pool.lengths[torch.unique(batch.queries)].sum())
    flops = 2 * 2 * 4 * h * (e + h) * steps
    b, length = batch.choices.shape
    if hasattr(model, "trunk") and not hasattr(model, "values"):
        first = model.trunk[0]
        later = sum(m.in_features * m.out_features for m in model.trunk[2:] if isinstance(m, torch.nn.Linear))
        later += sum(head.in_features * head.out_features for head in model.heads)
        rows = len(torch.unique(batch.queries.reshape(b, -1), dim=0)) if shared else b
        flops += 2 * (rows * first.in_features * first.out_features + b * later)
    else:
        d = model.feature.out_features
        flops += 2 * (b * length * 2 * 2 * h * d + b * length * d * len(model.value_indices))
    return 3 * flops


def train_step(model: PreferenceNet, optimizer: torch.optim.Optimizer, pool: PoolTensors, batch: Batch, shared: bool,
               bf16: bool) -> float:
    """One training step as ``train_one`` takes it (autocast forward, fp32 losses); its loss."""
    forward = model.forward_shared if shared else model.forward
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        logits = forward(pool, batch.queries, batch.choices)
    loss = head_losses([z.float() for z in logits], batch.targets).sum()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return float(loss.detach())


def time_step(model: PreferenceNet, pool: PoolTensors, batch: Batch, shared: bool, bf16: bool, repeats: int) -> tuple[float, float]:
    """Median seconds of one training step over ``repeats`` after a warm-up step, and the
    warm-up step's loss (of the initial weights, comparable across settings)."""
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    first_loss = train_step(model, optimizer, pool, batch, shared, bf16)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        train_step(model, optimizer, pool, batch, shared, bf16)
        times.append(time.perf_counter() - start)
    return float(np.median(times)), first_loss


def settings(architecture: str, bf16: str) -> list[tuple[str, bool, bool, bool]]:
    """(name, packed, shared, bf16) of each measured setting; ``bf16``: native, emulated or skip."""
    rows = [("packed fp32", True, False, False), ("fused fp32", False, False, False)]
    if architecture == "concat":
        rows.append(("fused fp32, shared", False, True, False))
    if bf16 != "skip":
        rows.append((f"fused bf16{' (emulated)' if bf16 == 'emulated' else ''}", False, False, True))
        if architecture == "concat":
            rows.append((f"fused bf16, shared{' (emulated)' if bf16 == 'emulated' else ''}", False, True, True))
    return rows


def measure_pool(pool: PoolTensors, peaks: dict[str, float], bf16: str, repeats: int) -> dict[str, float]:
    """Print every setting of both architectures on ``pool``; returns examples/s by setting."""
    paper = load_config("configs/paper.yaml")
    n_traj = len(pool.lengths)
    rates: dict[str, float] = {}
    for architecture in ("concat", "compositional"):
        rng = np.random.default_rng(0)
        batches = {False: random_batch(rng, n_traj, paper.dataset.queries, False),
                   True: random_batch(rng, n_traj, paper.dataset.queries, True)}
        baseline, baseline_loss = None, None
        for name, packed, shared, bf16_on in settings(architecture, bf16):
            torch.manual_seed(0)
            model = build_model(paper, HEADS, pool, architecture)
            model.encoder.packed = packed
            batch = batches[shared]
            if bf16_on and bf16 == "emulated":
                with torch.backends.mkldnn.flags(enabled=False):
                    seconds, loss = time_step(model, pool, batch, shared, True, 1)
            else:
                seconds, loss = time_step(model, pool, batch, shared, bf16_on, repeats)
            rate = BATCH / seconds
            gflops = step_flops(model, pool, batch, shared) / seconds / 1e9
            peak = peaks["bf16" if bf16_on else "fp32"]
            if baseline is None:
                baseline, baseline_loss = rate, loss
            distinct = len(torch.unique(batch.queries))
            same_batch = "" if shared else f", |loss - packed's| {abs(loss - baseline_loss):.1e}"
            print(f"  {architecture:<13} {name:<28} {rate:>8,.0f} ex/s  {rate / baseline:>5.2f}x  {seconds * 1e3:>7.0f} ms/step  "
                  f"{gflops:>6.1f} GFLOP/s = {gflops / peak:>4.0%} of {'bf16' if bf16_on else 'fp32'} peak  "
                  f"({distinct} distinct trajectories{same_batch})", flush=True)
            rates[f"{architecture} {name}"] = rate
    return rates


def worker(pool_path: str, threads: int, seconds: float) -> None:
    """One process training the paper architecture (fused fp32, per example) for ``seconds``."""
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    pool, _ = load_or_synthesise(Path(pool_path), *POOLS["paper-scale"][1:])
    paper = load_config("configs/paper.yaml")
    torch.manual_seed(0)
    model = build_model(paper, HEADS, pool)
    batch = random_batch(np.random.default_rng(0), len(pool.lengths), paper.dataset.queries, False)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    train_step(model, optimizer, pool, batch, False, False)  # warm-up
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        train_step(model, optimizer, pool, batch, False, False)
        steps += 1
    print(json.dumps({"examples_per_s": steps * BATCH / (time.perf_counter() - start)}))


def threads_comparison(pool_path: Path, seconds: float) -> None:
    """1 model on 2 threads against 2 models on 1 thread each, both as separate processes."""
    def run(threads: int, processes: int) -> float:
        command = [sys.executable, __file__, "--worker", str(pool_path), str(threads), str(seconds)]
        procs = [subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env={**os.environ, "OMP_NUM_THREADS": str(threads)})
                 for _ in range(processes)]
        return sum(json.loads(p.communicate()[0].strip().splitlines()[-1])["examples_per_s"] for p in procs)

    one = run(2, 1)
    two = run(1, 2)
    print(f"threads (paper-scale pool, fused fp32, per example, {seconds:.0f} s each): 1 model x 2 threads {one:,.0f} ex/s; "
          f"2 models x 1 thread {two:,.0f} ex/s in all ({two / 2:,.0f} each): {two / one:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, smaller peak matmuls, shorter thread runs")
    parser.add_argument("--default-pool", type=Path, default=data_root() / "default" / "02_trajectory_pool" / "trajectory_pool.json")
    parser.add_argument("--paper-pool", type=Path, default=data_root() / "paper_budget" / "02_trajectory_pool" / "trajectory_pool.json")
    parser.add_argument("--emulated-bf16", action="store_true", help="measure bf16 where the CPU has no native bf16 (slow)")
    parser.add_argument("--no-threads", action="store_true", help="skip the 1x2 against 2x1 thread comparison")
    parser.add_argument("--worker", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker[0], int(args.worker[1]), float(args.worker[2]))
        return
    torch.set_num_threads(2)
    torch.use_deterministic_algorithms(True)
    native = bf16_supported("cpu")
    bf16 = "native" if native else ("emulated" if args.emulated_bf16 else "skip")
    print(f"CPU: {cpu_name()}, {torch.get_num_threads()} threads, torch {torch.__version__}, capability "
          f"{torch.backends.cpu.get_cpu_capability()}, native bf16: {'yes' if native else 'no'}")
    big = 2048 if args.quick else 4096
    peaks = {"fp32": matmul_peak(torch.float32, big, 2.0 if args.quick else 4.0),
             "bf16": matmul_peak(torch.bfloat16, big if native else 512, 2.0 if args.quick else 4.0)}
    print(f"matmul peak: fp32 {peaks['fp32']:.0f} GFLOP/s ({big}^2), bf16 {peaks['bf16']:.0f} GFLOP/s "
          f"({big if native else 512}^2{'' if native else ', emulated'})")
    repeats = 2 if args.quick else 4
    rates: dict[str, dict[str, float]] = {}
    for label, path in (("default", args.default_pool), ("paper-scale", args.paper_pool)):
        pool, where = load_or_synthesise(path, *POOLS[label][1:])
        print(f"{label} pool: {where}; batch {BATCH}, paper sizes 64/128/16/512")
        rates[label] = measure_pool(pool, peaks, bf16, repeats)
    if bf16 == "skip":
        print("bf16: skipped (no native bf16 on this CPU; training refuses training.precision: bf16; --emulated-bf16 measures it)")
    concat = {k: v for k, v in rates["paper-scale"].items() if k.startswith("concat")}
    name, rate = max(concat.items(), key=lambda kv: kv[1])
    print(f"paper-scale epoch ({PAPER_EPOCH:,} train examples) at the best setting ({name}, {rate:,.0f} ex/s): "
          f"{PAPER_EPOCH / rate / 60:.1f} min extrapolated on 2 threads ({PAPER_EPOCH / concat['concat packed fp32'] / 60:.1f} min packed fp32)")
    if not args.no_threads:
        threads_comparison(args.paper_pool, 10.0 if args.quick else 30.0)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown CPU"


if __name__ == "__main__":
    main()
