"""The preference space P = P^1 x ... x P^N, declared by a config section."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..core.config import StudyConfig


def value_index_table(head_sizes: tuple[int, ...]) -> np.ndarray:
    """Shape (|P|, N), int64: preference p's value of each sub-preference (itertools.product order)."""
    return np.array(list(itertools.product(*(range(k) for k in head_sizes))), dtype=np.int64).reshape(-1, len(head_sizes))


@dataclass(frozen=True)
class SubPreference:
    """One sub-preference: its name, the feature it weighs and its values' weights."""

    name: str
    feature: str
    values: tuple[str, ...]
    weights: tuple[float, ...]


@dataclass(frozen=True)
class PreferenceSpace:
    """All combinations of sub-preference values.

    Preference ``p`` is row ``p`` of :attr:`value_indices` (itertools.product order).
    """

    sub_preferences: tuple[SubPreference, ...]

    @property
    def value_indices(self) -> np.ndarray:
        """Array of shape (|P|, N): the value index of each sub-preference."""
        return value_index_table(self.head_sizes).astype(np.int8)

    @property
    def weights(self) -> np.ndarray:
        """Array of shape (|P|, N): the weight each preference puts on each feature."""
        idx = self.value_indices
        return np.stack(
            [np.asarray(s.weights)[idx[:, n]] for n, s in enumerate(self.sub_preferences)], axis=1
        )

    @property
    def size(self) -> int:
        return int(np.prod([len(s.values) for s in self.sub_preferences]))

    @property
    def head_sizes(self) -> tuple[int, ...]:
        return tuple(len(s.values) for s in self.sub_preferences)

    @property
    def features(self) -> tuple[str, ...]:
        return tuple(s.feature for s in self.sub_preferences)

    def label(self, p: int) -> str:
        """Human-readable preference, e.g. ``closed/fewer/bowl_first``."""
        idx = self.value_indices[p]
        return "/".join(s.values[i] for s, i in zip(self.sub_preferences, idx))

    def words(self, p: int) -> str:
        """The preference as a reader reads it, e.g. ``closed / fewer / bowl first``."""
        return " / ".join(v.replace("_", " ") for v in self.label(p).split("/"))

    def index_of(self, value_indices: np.ndarray) -> np.ndarray:
        """Preference ids of value-index rows. Shape (..., N) -> (...)."""
        sizes = np.array(self.head_sizes)
        strides = np.array([int(np.prod(sizes[n + 1 :])) for n in range(len(sizes))])
        return (np.asarray(value_indices, dtype=np.int64) * strides).sum(axis=-1)


def preference_space_table(space: PreferenceSpace) -> pd.DataFrame:
    """One row per sub-preference value: its feature and weight."""
    return pd.DataFrame(
        [{"sub-preference": s.name, "value": v, "feature": s.feature, "weight": w}
         for s in space.sub_preferences for v, w in zip(s.values, s.weights)]
    )


def preference_space(config: StudyConfig) -> PreferenceSpace:
    """The preference space the config declares."""
    subs = tuple(
        SubPreference(name, sub.feature, tuple(sub.values), tuple(sub.values.values()))
        for name, sub in config.preferences.items()
    )
    return PreferenceSpace(subs)


def cost_matrix(feature_matrix: np.ndarray, space: PreferenceSpace) -> np.ndarray:
    """Cost of every trajectory under every preference.

    Args:
        feature_matrix: shape (T, N), feature n of trajectory t (the feature of sub-preference n).

    Returns:
        Array of shape (T, |P|): ``cost[t, p] = sum_n weight[p, n] * feature[t, n]``.
    """
    return np.asarray(feature_matrix, dtype=np.float64) @ space.weights.T
