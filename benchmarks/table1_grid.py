"""Batch size and learning rate by grid search on validation loss (paper Sec. IV-C), at a Table I setting.

    python benchmarks/table1_grid.py --config configs/table1_pairs_m120k_s0.yaml [--model distribution_none]
        [--batch-sizes 256 1024 4096] [--learning-rates 0.0003 0.001 0.003] [--workers 2] [--out FOLDER]

Trains one model of the config at every (batch size, learning rate), each on one thread, ``--workers``
at a time, with the config's every other setting (sizes, patience, epochs, data, seed), and scores each
point's kept state on the full validation split as stage 05 does (``train_point``). The checkpoints are
stage 05's own (``data/<study>/05_train_model/<model>/checkpoint_bs<B>_lr<LR>.pt``): an interrupted grid
resumes, and the point the config then names is not trained again by the sweep. Points already in
``FOLDER/grid_<model>.csv`` are kept and not trained again.

Writes ``FOLDER/grid_<model>.csv`` (default FOLDER: ``figures/<study>/``): per point the validation loss
and TPR of its kept state, its best and last epoch, and its wall seconds per phase (data, steps,
validation, checkpoints). The study's stages 01-04 must be done
(``python -m prefstudy run --config ... --to 04``).
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import platform
import sys
from pathlib import Path

import pandas as pd

from prefstudy.core.artifacts import atomic_write_text, figures_root
from prefstudy.core.config import load_config
from prefstudy.learning.train import PHASES, GridPoint


def model_inputs(study, model: str):
    """What stage 05 trains ``model`` of ``study`` on, read from the study's stages 01-04:
    (its stage, its ``ModelSpec``, the preference space, the pool's tensors, the train and
    validation examples)."""
    from prefstudy.chain.stages import Stage
    from prefstudy.learning.model import pool_tensors
    from prefstudy.learning.training_stage import ModelSpec, split_examples
    from prefstudy.planning.pool import load_pool
    from prefstudy.planning.preferences import preference_space

    stage = Stage.open(study, "05_train_model", variant=model)
    spec = ModelSpec.parse(model, study.training.architecture)
    space = preference_space(study)
    pool = load_pool(stage.upstream_path("02_trajectory_pool", "trajectory_pool.json"))
    dataset = stage.upstream_path("03_simulated_users", "train.npz").parent
    targets = stage.upstream_path("04_targets_and_baselines", "baselines.csv").parent
    train = split_examples(dataset, targets, "train", spec, space, study)
    val = split_examples(dataset, targets, "val", spec, space, study)
    return stage, spec, space, pool_tensors(pool.trajectories, study.training.with_state), train, val


def train_grid_point(config_path: str, model: str, point: GridPoint) -> dict:
    """One point, in its own process (one thread): its grid-table row with the phases' seconds."""
    os.environ.setdefault("MPLBACKEND", "agg")
    from prefstudy.learning.training_stage import train_point

    study = load_config(config_path)
    study = dataclasses.replace(study, training=dataclasses.replace(study.training, threads=1))
    stage, spec, space, tensors, train, val = model_inputs(study, model)
    _, result, row = train_point(study, spec, point, tensors, train, val, space, stage.folder)
    print(f"{point.tag}: val loss {row['val_loss']:.4f}, best epoch {row['best_epoch']}, stopped {row['epochs']}, "
          f"{row['wall_s']:.0f} s", flush=True)
    return {**row, **{f"{phase}_s": round(result.seconds.get(phase, 0.0), 1) for phase in PHASES}}


def _train_grid_point(task: tuple[str, str, GridPoint]) -> dict:
    return train_grid_point(*task)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True)
    parser.add_argument("--model", default="distribution_none")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[256, 1024, 4096])
    parser.add_argument("--learning-rates", type=float, nargs="+", default=[0.0003, 0.001, 0.003])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    study = load_config(args.config)
    if args.model not in study.training.models:
        print(f"{args.config}: model {args.model!r} is not in training.models", file=sys.stderr)
        return 2
    # the largest batches first: they finish soonest, so a grid stopped early has its cheap points
    # (each point resumes from its checkpoint when the grid runs again)
    points = [GridPoint(b, lr) for b in sorted(args.batch_sizes, reverse=True) for lr in args.learning_rates]
    out = args.out or figures_root() / study.name
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"grid_{args.model}.csv"
    # the points already in the table stay, and are not trained again (a grid run on a new machine
    # whose checkpoints are gone trains only what is missing)
    rows = pd.read_csv(path).to_dict("records") if path.exists() else []
    done = {(int(r["batch_size"]), float(r["learning_rate"])) for r in rows}
    todo = [p for p in points if (p.batch_size, p.learning_rate) not in done]
    print(f"{len(done)} points in {path}, {len(todo)} to train: {', '.join(p.tag for p in todo)}", flush=True)
    table = pd.DataFrame(rows)
    with multiprocessing.get_context("spawn").Pool(args.workers) as workers:
        for row in workers.imap_unordered(_train_grid_point, [(args.config, args.model, p) for p in todo], chunksize=1):
            rows.append(row)  # the table so far, after every point: a grid stopped early keeps its finished points
            table = pd.DataFrame(rows).sort_values(["batch_size", "learning_rate"])
            atomic_write_text(path, table.to_csv(index=False))
    chosen = table.loc[table.val_loss.idxmin()]
    print(table.drop(columns=["alphas"]).to_string(index=False))
    print(f"lowest validation loss: batch {int(chosen.batch_size)}, learning rate {chosen.learning_rate:g} "
          f"({args.workers} points at a time, one thread each, on {platform.processor() or platform.machine()}); wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
