"""Evaluating predictors on the test split at each noise level (beta_eval)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import streams
from ..core.artifacts import load_npz
from ..core.config import StudyConfig
from ..data.baselines import perfectly_rational, uniform_chance
from ..data.dataset import DatasetSplit, load_choice_model, load_split
from ..data.posterior import exact_posterior, map_preference
from ..data.targets import answer_codes, consistent_mask
from ..data.users import ChoiceModel, beta_label
from ..planning.preferences import PreferenceSpace
from .metrics import accepted, bootstrap_interval, correct, head_accuracy


@dataclass(frozen=True)
class TestContext:
    """What every evaluation needs.

    Attributes:
        split: the test split.
        costs: shape (T, |P|).
        codes: shape (n_seq, |P|), noise-free answer codes of the test sequences.
        seen: shape (|P|,), True for preferences of the train split.
        choice: the choice model that generated the data (stage 03's ``choice_model.json``).
        train_preferences: shape (P_train,), the train split's preferences.
    """

    split: DatasetSplit
    costs: np.ndarray
    codes: np.ndarray
    seen: np.ndarray
    space: PreferenceSpace
    config: StudyConfig
    choice: ChoiceModel
    train_preferences: np.ndarray

    @property
    def levels(self) -> tuple[float | None, ...]:
        return (None, *self.config.users.betas)


def test_context(dataset_folder: Path, space: PreferenceSpace, config: StudyConfig) -> TestContext:
    costs = np.asarray(load_npz(Path(dataset_folder) / "costs.npz")["costs"])
    test = load_split(dataset_folder, "test")
    train = load_split(dataset_folder, "train")
    seen = np.zeros(space.size, dtype=bool)
    seen[np.asarray(train.preferences)] = True
    choice = load_choice_model(dataset_folder)
    return TestContext(test, costs, answer_codes(np.asarray(test.queries), costs, choice.tau), seen, space, config, choice,
                       np.asarray(train.preferences, dtype=np.int64))


def evaluate(context: TestContext, predicted: np.ndarray, beta_eval: float | None, model: str, seed: int, draws: int = 1000) -> list[dict]:
    """TPR and AOR (with 95% sequence-bootstrap intervals), TPR on seen and unseen
    preferences, and per-head accuracy of one predictor at one noise level."""
    split = context.split
    true = np.asarray(split.example_preference, dtype=np.int64)
    sequence = np.asarray(split.example_sequence)
    rng = streams.rng(seed, "bootstrap", *streams.name_keys(model))
    rows = []
    tpr = correct(predicted, true)
    hits = {"TPR": (tpr, sequence), "AOR": (accepted(predicted, true, sequence, context.codes), sequence)}
    seen = context.seen[true]
    for subset, mask in (("seen", seen), ("unseen", ~seen)):
        if mask.any():
            hits[f"TPR {subset}"] = (tpr[mask], sequence[mask])
    for metric, (values, seq) in hits.items():
        estimate, low, high = bootstrap_interval(values, seq, rng, draws)
        rows.append({"model": model, "beta_eval": beta_label(beta_eval), "metric": metric,
                     "estimate": estimate, "low": low, "high": high, "n": int(values.size)})
    for n, acc in enumerate(head_accuracy(predicted, true, context.space.value_indices)):
        rows.append({"model": model, "beta_eval": beta_label(beta_eval), "metric": f"head {context.space.sub_preferences[n].name}",
                     "estimate": float(acc), "low": np.nan, "high": np.nan, "n": int(true.size)})
    return rows


def bayes_optimal(context: TestContext, beta_eval: float | None, beta_assumed: float | None, rng: np.random.Generator) -> np.ndarray:
    """MAP of the exact posterior under ``beta_assumed`` on the test data of ``beta_eval``
    (ties broken at random)."""
    split = context.split
    posterior = exact_posterior(np.asarray(split.queries), np.asarray(split.example_sequence),
                                split.choices(beta_eval), context.costs, beta_assumed, context.choice)
    return map_preference(posterior, rng)


def train_prior_ceiling(context: TestContext, beta_eval: float | None, rng: np.random.Generator) -> np.ndarray:
    """MAP of the exact posterior whose prior is uniform over the **train** split's
    preferences (zero elsewhere), at the true beta_eval: what a perfect fit of the training
    distribution scores on test. Equal to the Bayes-optimal predictor under ``split: pairs``."""
    split = context.split
    posterior = exact_posterior(np.asarray(split.queries), np.asarray(split.example_sequence),
                                split.choices(beta_eval), context.costs, beta_eval, context.choice)
    prior = np.zeros(context.space.size)
    prior[context.train_preferences] = 1.0
    restricted = posterior * prior
    empty = restricted.sum(axis=1) == 0  # no train preference explains the answers: uniform over them
    restricted[empty] = prior
    return map_preference(restricted / restricted.sum(axis=1, keepdims=True), rng)


def baseline_rows(context: TestContext, seed: int, draws: int = 1000) -> pd.DataFrame:
    """PR, uniform chance and the Bayes-optimal predictor at every beta_eval, and the
    Bayes-optimal predictor under every misspecified beta."""
    split = context.split
    rows: list[dict] = []
    for b, beta_eval in enumerate(context.levels):
        choices = split.choices(beta_eval)
        rng = streams.rng(seed, "pr_ties", b)
        consistent = consistent_mask(context.codes, np.asarray(split.example_sequence), choices)
        rows += evaluate(context, perfectly_rational(consistent, rng), beta_eval, "PR", seed, draws)
        fallback = float((~consistent.any(axis=1)).mean())  # PR then draws from all of P
        rows.append({"model": "PR", "beta_eval": beta_label(beta_eval), "metric": "fallback", "estimate": fallback,
                     "low": np.nan, "high": np.nan, "n": int(len(consistent))})
        rows += evaluate(context, uniform_chance(len(split), context.space.size, rng), beta_eval, "uniform", seed, draws)
        for beta_assumed in context.levels:
            name = "Bayes-optimal" if beta_assumed == beta_eval else f"Bayes-optimal (assumes β={beta_label(beta_assumed)})"
            rows += evaluate(context, bayes_optimal(context, beta_eval, beta_assumed, rng), beta_eval, name, seed, draws)
        rows += evaluate(context, train_prior_ceiling(context, beta_eval, rng), beta_eval, "train-prior ceiling", seed, draws)
    return pd.DataFrame(rows)
