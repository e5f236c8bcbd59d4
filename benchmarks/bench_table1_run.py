"""A Table I run's wall time at two settings of the batch grid, measured in one process.

    python benchmarks/bench_table1_run.py --config configs/table1_pairs_m120k_s0.yaml
        --grid figures/table1_pairs_m120k_s0/grid_distribution_none.csv
        [--model distribution_none] [--baseline 256:0.001] [--chosen 1024:0.0003] [--epochs 1]

For each setting, trains ``--epochs`` epochs of the model on the study's real data (its stages
01-04 must be done), on one thread, from a fresh start, with the run's own schedule (an evaluation
on a 5% validation sample every 5% of an epoch, checkpoints as ``training.checkpoint_every_s`` says), and records the
wall seconds of each phase (data, steps, validation, checkpoints). A whole run's wall time is then
those seconds per epoch times the epochs that setting's grid run trained before it stopped (the grid
table's ``epochs``): every epoch of a run costs the same, so the product is the run's wall time on
this machine, idle, without training all of it again. Prints per setting the phase shares, the
epochs to best and to stop, and the run's wall time, then the chosen setting's share of the
baseline's, and the validation losses of both.

Run it with nothing else on the cores (``uptime`` is printed before and after): the ratio is between
two measurements of the same process, the absolute seconds are this machine's.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import tempfile
from pathlib import Path

import pandas as pd
import torch

from prefstudy.core.config import load_config
from prefstudy.learning.train import PHASES, GridPoint, train_one

sys.path.insert(0, str(Path(__file__).resolve().parent))
from table1_grid import model_inputs  # noqa: E402


def _point(text: str) -> GridPoint:
    batch, lr = text.split(":")
    return GridPoint(int(batch), float(lr))


def epoch_seconds(config_path: str, model: str, point: GridPoint, epochs: float) -> dict[str, float]:
    """Wall seconds per epoch of each phase of :data:`PHASES` for ``epochs`` epochs of ``point``."""
    study = load_config(config_path)
    study = dataclasses.replace(study, training=dataclasses.replace(study.training, threads=1, max_epochs=epochs, max_epochs_by_architecture={}))
    _, spec, space, tensors, train, val = model_inputs(study, model)
    with tempfile.TemporaryDirectory() as folder:
        result = train_one(study, point, tensors, train, val, space.head_sizes, Path(folder) / "checkpoint.pt",
                           study.training_seed, architecture=spec.architecture)
    return {phase: result.seconds.get(phase, 0.0) / epochs for phase in PHASES}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True)
    parser.add_argument("--grid", type=Path, required=True)
    parser.add_argument("--model", default="distribution_none")
    parser.add_argument("--baseline", type=_point, default=GridPoint(256, 0.001))
    parser.add_argument("--chosen", type=_point, required=True)
    parser.add_argument("--epochs", type=float, default=1.0)
    args = parser.parse_args(argv)
    table = pd.read_csv(args.grid).set_index(["batch_size", "learning_rate"])
    print(f"{platform.processor() or platform.machine()}, torch {torch.__version__}, "
          f"{torch.backends.cpu.get_cpu_capability()}; load before: {os.getloadavg()[0]:.2f}")
    runs = {}
    for name, point in (("baseline", args.baseline), ("chosen", args.chosen)):
        row = table.loc[(point.batch_size, point.learning_rate)]
        seconds = epoch_seconds(args.config, args.model, point, args.epochs)
        per_epoch = sum(seconds.values())
        runs[name] = per_epoch * row.epochs
        shares = ", ".join(f"{phase} {seconds[phase] / per_epoch:.0%}" for phase in PHASES)
        print(f"{name} {point.tag}: {per_epoch:.1f} s per epoch ({shares}); best epoch {row.best_epoch:.1f}, "
              f"stopped at {row.epochs:.1f}: a run of {runs[name]:.0f} s; full-validation loss {row.val_loss:.4f}")
    print(f"chosen / baseline wall time: {runs['chosen'] / runs['baseline']:.3f}; load after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
