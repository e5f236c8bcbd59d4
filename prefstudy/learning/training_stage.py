"""Notebook 05's steps: one model = one supervision at one beta_train, grid-searched."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import torch

from ..core.artifacts import load_npz
from ..core.config import StudyConfig, split_model_name
from ..data.dataset import load_choice_model, load_split
from ..data.posterior import exact_posterior, marginals
from ..data.target_files import load_pmf
from ..data.users import beta_label
from ..measures.metrics import correct
from ..measures.scoring import TestContext, evaluate
from ..planning.pool import TrajectoryPool
from ..planning.preferences import PreferenceSpace
from .examples import Examples
from .model import PoolTensors, pool_tensors
from .train import (
    SELECTION_RULES,
    GridPoint,
    TrainResult,
    build_model,
    grid,
    predict,
    selection_score,
    train_one,
    validation_metrics,
)


@dataclass(frozen=True)
class ModelSpec:
    """``[<architecture>_]<supervision>_<beta>``: e.g. ``distribution_none`` (the paper's
    architecture), ``noisy_distribution_0.5``, ``compositional_single_10``."""

    architecture: str
    supervision: str
    beta_name: str
    name: str

    @classmethod
    def parse(cls, name: str, default_architecture: str = "concat") -> ModelSpec:
        return cls(*split_model_name(name, default_architecture), name)

    @property
    def beta(self) -> float | None:
        return None if self.beta_name == "none" else float(self.beta_name)


def split_examples(dataset_folder: Path, targets_folder: Path, split_name: str, spec: ModelSpec, space: PreferenceSpace, config: StudyConfig) -> Examples:
    """Inputs (the choices of users at beta_train) and the supervision's targets."""
    split = load_split(dataset_folder, split_name)
    queries = split.example_queries()
    choices = np.asarray(split.choices(spec.beta))
    n_heads = len(space.head_sizes)
    if spec.supervision == "single":
        values = space.value_indices[np.asarray(split.example_preference)]
        targets = [np.eye(k, dtype=np.float32)[values[:, n]] for n, k in enumerate(space.head_sizes)]
    elif spec.supervision == "distribution":
        targets, _ = load_pmf(targets_folder, None, split_name, n_heads)
    elif spec.supervision == "noisy_distribution":
        targets, _ = load_pmf(targets_folder, spec.beta, split_name, n_heads)
    else:  # exact-posterior marginals under beta_train
        costs = np.asarray(load_npz(Path(dataset_folder) / "costs.npz")["costs"])
        post = exact_posterior(np.asarray(split.queries), np.asarray(split.example_sequence), choices, costs, spec.beta,
                               load_choice_model(dataset_folder))
        targets = marginals(post, space.value_indices, space.head_sizes)
    return Examples(queries, choices, list(targets), space.value_indices[np.asarray(split.example_preference)],
                    np.asarray(split.example_sequence))


def train_point(config: StudyConfig, spec: ModelSpec, point: GridPoint, tensors: PoolTensors, train: Examples, val: Examples,
                space: PreferenceSpace, folder: Path, on_evaluation: Callable[[dict], None] | None = None) -> tuple[float, TrainResult, dict]:
    """Train one grid point (resuming from its checkpoint in ``folder``) and score its kept state on
    the full validation split.

    Returns:
        The selection score (lower is better), the result, and its row of the grid table
        (``wall_s``: its training's wall seconds, over every session that trained it).
    """
    result = train_one(config, point, tensors, train, val, space.head_sizes, folder / f"checkpoint_{point.tag}.pt",
                       config.training_seed, on_evaluation, spec.architecture)
    model = _eval_model(config, spec, result.best_state, tensors, space)
    metrics = validation_metrics(model, tensors, val, np.arange(len(val)), "cpu")
    row = {"batch_size": point.batch_size, "learning_rate": point.learning_rate, "val_loss": metrics["loss"],
           "val_tpr": metrics["tpr"], "evaluations": len(result.history), "steps": result.history[-1]["step"],
           "epochs": round(result.history[-1]["epoch"], 3), "best_epoch": round(result.kept[config.training.selection].epoch, 3),
           "alphas": np.round(result.alphas, 3).tolist(), "wall_s": round(sum(result.seconds.values()), 1)}
    return selection_score(metrics, config.training.selection), result, row


def run_grid(
    config: StudyConfig, spec: ModelSpec, pool: TrajectoryPool, train: Examples, val: Examples, space: PreferenceSpace,
    folder: Path, on_evaluation: Callable[[dict], None] | None = None,
) -> tuple[TrainResult, pd.DataFrame, PoolTensors, dict[str, pd.DataFrame]]:
    """Train every grid point (:func:`train_point`); select on the full validation split by
    ``training.selection`` (loss, or TPR with users at the model's beta_train).

    Returns:
        The selected result, one row per grid point, the pool tensors, and each grid point's
        loss curves.
    """
    tensors = pool_tensors(pool.trajectories, config.training.with_state)
    scored = [train_point(config, spec, point, tensors, train, val, space, folder, on_evaluation) for point in grid(config.training)]
    best = min(scored, key=lambda r: r[0])[1]
    histories = {result.point.tag: history_frame(result) for _, result, _ in scored}
    return best, pd.DataFrame([row for _, _, row in scored]), tensors, histories


def _eval_model(config: StudyConfig, spec: ModelSpec, state: dict, tensors: PoolTensors, space: PreferenceSpace):
    model = build_model(config, space.head_sizes, tensors, spec.architecture)
    model.load_state_dict(state)
    model.eval()
    return model


def evaluate_trained(config: StudyConfig, spec: ModelSpec, result: TrainResult, tensors: PoolTensors, context: TestContext, space: PreferenceSpace, draws: int) -> pd.DataFrame:
    """The selected model on the full test split at every beta_eval."""
    torch.set_num_threads(config.training.threads)
    model = _eval_model(config, spec, result.best_state, tensors, space)
    rows = []
    queries = context.split.example_queries()
    for beta_eval in context.levels:
        values = predict(model, tensors, queries, context.split.choices(beta_eval), "cpu")
        rows += evaluate(context, space.index_of(values), beta_eval, spec.name, config.seed, draws)
    return pd.DataFrame(rows)


def selection_comparison(config: StudyConfig, spec: ModelSpec, result: TrainResult, evaluation: pd.DataFrame,
                         tensors: PoolTensors, context: TestContext, space: PreferenceSpace) -> pd.DataFrame:
    """What each selection rule kept in the selected grid point's run, and its test TPR.

    One row per rule of :data:`SELECTION_RULES`: the step it kept, the validation loss and
    TPR of that evaluation's sample, and the test TPR at every beta_eval (point estimates;
    the selected rule's are ``evaluation``'s, a state kept at the same step shares them).
    Early stopping followed the configured rule, so the other rule saw only those steps.
    """
    torch.set_num_threads(config.training.threads)
    selected = result.kept[config.training.selection]
    tpr = evaluation[evaluation.metric == "TPR"].set_index("beta_eval").estimate
    true = np.asarray(context.split.example_preference, dtype=np.int64)
    queries = context.split.example_queries()
    rows = []
    for rule in SELECTION_RULES:
        kept = result.kept[rule]
        if kept.step == selected.step:
            test = tpr.to_dict()
        else:
            model = _eval_model(config, spec, kept.state, tensors, space)
            test = {beta_label(b): float(correct(space.index_of(predict(model, tensors, queries, context.split.choices(b), "cpu")), true).mean())
                    for b in context.levels}
        rows.append({"model": spec.name, "rule": rule, "selected": rule == config.training.selection, "step": kept.step,
                     "epoch": round(kept.epoch, 3), "val_loss": kept.val_loss, "val_tpr": kept.val_tpr,
                     **{f"TPR {b}": test[b] for b in tpr.index}})
    return pd.DataFrame(rows)


def load_trained(config: StudyConfig, space: PreferenceSpace, tensors: PoolTensors, models_folder: Path, name: str):
    """Stage 05's selected model ``name`` in eval mode, or None when it was not trained."""
    path = Path(models_folder) / name / "best_model.pt"
    if not path.is_file():
        return None
    spec = ModelSpec.parse(name, config.training.architecture)
    return _eval_model(config, spec, torch.load(path, map_location="cpu", weights_only=True), tensors, space)


def peak_rss_mib() -> float:
    """This process's peak resident memory in MiB (Linux: ru_maxrss is in KiB). Pages of the
    memory-mapped dataset that training touched count, though every process shares them."""
    import resource

    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)


def history_frame(result: TrainResult) -> pd.DataFrame:
    return pd.DataFrame(result.history)
