"""The dataset D: query sequences answered by simulated users, split 60/20/20.

Queries pair two distinct trajectories of the same episode. The pairs are split into
disjoint train/val/test sets, and (``split: pairs_and_preferences``, the paper's setting) so
are the preferences. A split's sequences draw L pairs from its pair set, and **every
preference of the split answers every sequence of the split**, so examples with the same
queries and different preferences exist (what the PMF targets of notebook 04 need).

Per split, one ``.npz`` of compact integer arrays (uncompressed, so they memory-map):

* ``preferences`` (P_s,) the split's preference ids;
* ``queries`` (n_seq, L, 2) trajectory ids (a, b) of each query;
* ``example_sequence`` (M_s,) and ``example_preference`` (M_s,) for each example;
* ``choices_none`` (M_s, L) noise-free choices; ``choices_b<beta>`` (M_s, L) noisy ones.

Example m = (sequence s, preference index j, replicate r) sits at
``m = (s * P_s + j) * replicates + r``, except under ``split: examples`` (a diagnosis of a
leaky split): there one grid of all sequences and all preferences is built and its examples
are assigned to train/val/test at random, so every split holds all the sequences in
``queries`` and a random subset of the grid's examples, in grid order.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import streams
from ..core.artifacts import atomic_save_npz, atomic_write_json, load_npz
from ..core.config import HEADLINE_SPLIT, StudyConfig
from ..core.errors import ArtifactError, ConfigError
from ..planning.preferences import PreferenceSpace
from .users import ChoiceModel, noise_free_choices, sample_choices

SPLITS = ("train", "val", "test")


def choice_key(beta: float | None) -> str:
    return "choices_none" if beta is None else f"choices_b{beta:g}"


def episode_pairs(episode_index: np.ndarray) -> np.ndarray:
    """All unordered pairs (i < j) of distinct trajectories of the same episode.

    Args:
        episode_index: shape (T,), the episode of each pool trajectory.

    Returns:
        Array of shape (n_pairs, 2), int32.
    """
    pairs = []
    for e in np.unique(episode_index):
        ids = np.flatnonzero(episode_index == e)
        i, j = np.triu_indices(len(ids), k=1)
        pairs.append(np.stack([ids[i], ids[j]], axis=1))
    return np.concatenate(pairs).astype(np.int32) if pairs else np.zeros((0, 2), np.int32)


def _cut(n: int, fractions: tuple[float, ...]) -> list[slice]:
    bounds = np.round(np.cumsum([0, *fractions]) * n).astype(int)
    return [slice(bounds[i], bounds[i + 1]) for i in range(3)]


def split_preferences(space: PreferenceSpace, config: StudyConfig) -> dict[str, np.ndarray]:
    """Preference ids of each split.

    ``pairs``: every preference everywhere. ``pairs_and_preferences``: a seeded 60/20/20
    partition, redrawn until every value of every sub-preference occurs in train (a head
    cannot predict a value it never saw).
    """
    if config.dataset.split != HEADLINE_SPLIT:
        return {name: np.arange(space.size, dtype=np.int16) for name in SPLITS}
    rng = streams.rng(config.seed, "preference_split")
    values = space.value_indices
    for _ in range(1000):
        order = rng.permutation(space.size)
        parts = [np.sort(order[s]).astype(np.int16) for s in _cut(space.size, config.dataset.fractions)]
        train_values = values[parts[0]]
        if all(len(np.unique(train_values[:, n])) == k for n, k in enumerate(space.head_sizes)) and all(len(p) for p in parts):
            return dict(zip(SPLITS, parts))
    raise ArtifactError("no preference split puts every sub-preference value in train; use dataset.split: pairs")


def split_pairs(pairs: np.ndarray, config: StudyConfig) -> dict[str, np.ndarray]:
    """A seeded 60/20/20 partition of the trajectory pairs (disjoint across splits)."""
    order = streams.rng(config.seed, "pair_split").permutation(len(pairs))
    parts = {name: pairs[order[s]] for name, s in zip(SPLITS, _cut(len(pairs), config.dataset.fractions))}
    empty = [name for name, p in parts.items() if len(p) == 0]
    if empty:
        raise ArtifactError(f"split {empty[0]} gets no trajectory pairs ({len(pairs)} in all); plan a larger pool (planner.top_k, episodes.count)")
    return parts


def sequences_per_split(space: PreferenceSpace, config: StudyConfig) -> dict[str, int]:
    """Sequences per split: M = sum_s n_seq_s * P_s * replicates is close to ``examples``
    with the preference-disjoint split's P_s (the paper's). Both splits get these same
    numbers of sequences, so that comparing them isolates the split; under ``split: pairs``
    every split has all of P, so its M is larger by |P| / P_s."""
    d = config.dataset
    disjoint = [s.stop - s.start for s in _cut(space.size, d.fractions)]
    return {
        name: max(1, round(frac * d.examples / (max(1, p) * d.replicates)))
        for name, frac, p in zip(SPLITS, d.fractions, disjoint)
    }


def _unclamped_sequences(space: PreferenceSpace, config: StudyConfig, examples: int) -> dict[str, int]:
    d = config.dataset
    disjoint = [s.stop - s.start for s in _cut(space.size, d.fractions)]
    return {name: round(frac * examples / (max(1, p) * d.replicates)) for name, frac, p in zip(SPLITS, d.fractions, disjoint)}


def smallest_examples(space: PreferenceSpace, config: StudyConfig) -> int:
    """The smallest ``dataset.examples`` that gives every split at least one sequence, so that
    every preference of every split (the test split's included) has an example."""
    examples = 1
    while min(_unclamped_sequences(space, config, examples).values()) < 1:
        examples += 1
    return examples


def dataset_size_problem(space: PreferenceSpace, config: StudyConfig) -> str | None:
    """One line naming ``dataset.examples`` when it is too small for the split to give every
    preference of every split an example (it would be rounded up in silence), else None."""
    examples = config.dataset.examples
    short = [name for name, n in _unclamped_sequences(space, config, examples).items() if n < 1]
    if not short:
        return None
    return (f"key 'dataset.examples': {examples} is too small: split {short[0]} would get no query sequence, so its "
            f"preferences would have no example; give at least {smallest_examples(space, config)} "
            f"(with {space.size} preferences and dataset.replicates {config.dataset.replicates})")


def split_queries(split: int, pairs: np.ndarray, n_sequences: int, config: StudyConfig) -> np.ndarray:
    """A split's query sequences, shape (n_seq, L, 2): L pairs each, each shown in a random order."""
    L = config.dataset.queries
    rng = streams.rng(config.seed, "query_sequences", split)
    chosen = pairs[rng.integers(len(pairs), size=(n_sequences, L))]  # (n_seq, L, 2)
    flip = rng.random((n_sequences, L)) < 0.5  # show each pair in a random order
    return np.where(flip[..., None], chosen[..., ::-1], chosen).astype(np.int32)


def calibration_examples(pool_episode_index: np.ndarray, costs: np.ndarray, space: PreferenceSpace, config: StudyConfig,
                       size: int = 10_000) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free examples of the headline split's **train** split for the kappa calibration
    (never test). Every reading of the split (``dataset.split``) calibrates on these same
    examples, so that kappa, and with it the noisy users, is the same for every reading: a
    difference between readings is the split's alone.

    Returns:
        ``sequences`` (n_seq, L, 2), ``example_sequence`` (m,) and ``example_preference`` (m,)
        of at most ``size`` examples, a seeded sample of the split's (sequence, preference) grid.
    """
    config = dataclasses.replace(config, dataset=dataclasses.replace(config.dataset, split=HEADLINE_SPLIT))
    preferences = split_preferences(space, config)["train"]
    pairs = split_pairs(episode_pairs(pool_episode_index), config)["train"]
    sequences = split_queries(0, pairs, sequences_per_split(space, config)["train"], config)
    total = len(sequences) * len(preferences)
    pick = np.sort(streams.rng(config.seed, "calibration_examples").choice(total, size=min(size, total), replace=False))
    return sequences, (pick // len(preferences)).astype(np.int64), preferences[pick % len(preferences)].astype(np.int64)


def build_split(
    split: int, pairs: np.ndarray, preferences: np.ndarray, n_sequences: int, costs: np.ndarray, config: StudyConfig,
    choice: ChoiceModel,
) -> dict[str, np.ndarray]:
    """One split's arrays (see the module docstring), vectorised over examples.

    Args:
        split: 0, 1, 2 for train, val, test (selects the random streams).
        pairs: shape (n_pairs, 2), the split's trajectory pairs.
        preferences: shape (P_s,), the split's preference ids.
        n_sequences: number of query sequences.
        costs: shape (T, |P|), the cost of every trajectory under every preference.
        choice: the users' choice model (kappa resolved).
    """
    L, R = config.dataset.queries, config.dataset.replicates
    queries = split_queries(split, pairs, n_sequences, config)
    # (n_seq, P_s, L): cost of a and b under each preference of the split
    cost_a = costs[queries[..., 0]][..., preferences].transpose(0, 2, 1)
    cost_b = costs[queries[..., 1]][..., preferences].transpose(0, 2, 1)
    n_ex = n_sequences * len(preferences) * R
    out = {
        "preferences": preferences.astype(np.int16),
        "queries": queries,
        "example_sequence": np.repeat(np.arange(n_sequences, dtype=np.int32), len(preferences) * R),
        "example_preference": np.tile(np.repeat(preferences.astype(np.int16), R), n_sequences),
    }
    out[choice_key(None)] = np.repeat(noise_free_choices(cost_a, cost_b, choice.tau), R, axis=1).reshape(n_ex, L)
    for b, beta in enumerate(config.users.betas):
        beta_rng = streams.rng(config.seed, "answers", split, b)
        noisy = sample_choices(cost_a[:, :, None, :], cost_b[:, :, None, :] + np.zeros((1, 1, R, 1)), beta, choice.tau, beta_rng,
                               choice.kappa, choice.kind)
        out[choice_key(beta)] = noisy.reshape(n_ex, L)
    return out


def build_dataset(folder: Path, pool_episode_index: np.ndarray, costs: np.ndarray, space: PreferenceSpace, config: StudyConfig,
                  choice: ChoiceModel) -> dict[str, dict]:
    """Build and save all three splits and ``choice_model.json``; returns per-split sizes.

    Raises:
        ConfigError: naming ``dataset.examples`` when it is too small for every split.
    """
    problem = dataset_size_problem(space, config)
    if problem is not None:
        raise ConfigError(f"configs/{config.name}.yaml: {problem}")
    preferences = split_preferences(space, config)
    n_seq = sequences_per_split(space, config)
    atomic_write_json(folder / "choice_model.json", dataclasses.asdict(choice))
    if config.dataset.split == "examples":
        return _build_examples_split(folder, pool_episode_index, costs, space, config, choice, sum(n_seq.values()))
    pairs = split_pairs(episode_pairs(pool_episode_index), config)
    sizes = {}
    for s, name in enumerate(SPLITS):
        arrays = build_split(s, pairs[name], preferences[name], n_seq[name], costs, config, choice)
        atomic_save_npz(folder / f"{name}.npz", **arrays)
        sizes[name] = {"sequences": n_seq[name], "preferences": len(preferences[name]),
                       "pairs": len(pairs[name]), "examples": len(arrays["example_sequence"])}
        del arrays
    return sizes


def _build_examples_split(folder: Path, pool_episode_index: np.ndarray, costs: np.ndarray, space: PreferenceSpace,
                          config: StudyConfig, choice: ChoiceModel, n_sequences: int) -> dict[str, dict]:
    """``split: examples``: one grid of ``n_sequences`` sequences over all pairs, answered by
    every preference, its examples assigned to the splits by a seeded permutation."""
    pairs = episode_pairs(pool_episode_index)
    grid = build_split(0, pairs, np.arange(space.size), n_sequences, costs, config, choice)
    order = streams.rng(config.seed, "example_split").permutation(len(grid["example_sequence"]))
    sizes = {}
    for name, part in zip(SPLITS, _cut(len(order), config.dataset.fractions)):
        chosen = np.sort(order[part])
        arrays = {key: value if key in ("preferences", "queries") else value[chosen] for key, value in grid.items()}
        atomic_save_npz(folder / f"{name}.npz", **arrays)
        sizes[name] = {"sequences": int(len(np.unique(arrays["example_sequence"]))), "preferences": space.size,
                       "pairs": len(pairs), "examples": len(chosen)}
    return sizes


def seen_in_train(train: DatasetSplit, split: DatasetSplit, beta: float | None) -> np.ndarray:
    """Shape (M_s,): whether each example's (queries, answers at ``beta``) also occur as a
    training example, the leak a split can have (none under the disjoint-pair splits)."""

    def keys(part: DatasetSplit) -> np.ndarray:
        rows = np.concatenate([np.asarray(part.example_queries(), dtype=np.int32).reshape(len(part), -1),
                               np.asarray(part.choices(beta), dtype=np.int32)], axis=1)
        rows = np.ascontiguousarray(rows)
        return rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()

    return np.isin(keys(split), keys(train))


@dataclass(frozen=True)
class DatasetSplit:
    """One split, memory-mapped. Arrays as in the module docstring."""

    name: str
    arrays: dict[str, np.ndarray]

    @property
    def queries(self) -> np.ndarray:
        return self.arrays["queries"]

    @property
    def preferences(self) -> np.ndarray:
        return self.arrays["preferences"]

    @property
    def example_sequence(self) -> np.ndarray:
        return self.arrays["example_sequence"]

    @property
    def example_preference(self) -> np.ndarray:
        return self.arrays["example_preference"]

    def __len__(self) -> int:
        return len(self.example_sequence)

    def choices(self, beta: float | None) -> np.ndarray:
        """Shape (M_s, L): the choices of the noise-free (``None``) or a noisy user."""
        key = choice_key(beta)
        if key not in self.arrays:
            raise ArtifactError(f"split {self.name}: no choices for beta={beta}; betas in the data: "
                                f"{', '.join(k[9:] for k in self.arrays if k.startswith('choices_b'))}")
        return self.arrays[key]

    def example_queries(self) -> np.ndarray:
        """Shape (M_s, L, 2): the trajectory ids of each example's queries."""
        return self.queries[self.example_sequence]


def load_split(folder: Path, name: str) -> DatasetSplit:
    """Memory-map one split written by :func:`build_dataset`."""
    arrays = load_npz(Path(folder) / f"{name}.npz")
    missing = {"preferences", "queries", "example_sequence", "example_preference", "choices_none"} - set(arrays)
    if missing:
        raise ArtifactError(f"{Path(folder) / (name + '.npz')}: missing arrays {sorted(missing)}; rerun stage 03 with --force")
    return DatasetSplit(name, arrays)


def load_choice_model(folder: Path) -> ChoiceModel:
    """The choice model stage 03 used (``choice_model.json`` beside the splits)."""
    path = Path(folder) / "choice_model.json"
    try:
        return ChoiceModel(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError) as error:
        raise ArtifactError(f"{path}: missing or damaged ({type(error).__name__}); rerun stage 03 with --force") from None


def split_table(folder: Path, config: StudyConfig) -> pd.DataFrame:
    """Per split: sizes, its share of the examples, the share of its examples whose queries
    and noise-free answers also occur in train (1 for train itself), the fraction of
    noise-free ties, and how often each noisy user's choice differs from the noise-free one."""
    rows = []
    parts = {name: load_split(folder, name) for name in SPLITS}
    total = sum(len(part) for part in parts.values())
    for name, split in parts.items():
        clean = np.asarray(split.choices(None))
        row = {"split": name, "sequences": int(len(np.unique(np.asarray(split.example_sequence)))),
               "preferences": len(split.preferences), "examples": len(split),
               "share of examples": len(split) / total,
               "(queries, answers) in train": float(seen_in_train(parts["train"], split, None).mean()),
               "ties (noise-free)": float((clean == 2).mean())}
        for beta in config.users.betas:
            row[f"changed at β={beta:g}"] = float((np.asarray(split.choices(beta)) != clean).mean())
        rows.append(row)
    return pd.DataFrame(rows)


def example_queries(split: DatasetSplit, trajectories: tuple, space: PreferenceSpace, count: int) -> list[tuple]:
    """The first ``count`` queries of the split's first example, with the question and the
    noise-free user's answer: (trajectory a, trajectory b, title) for :func:`figures.query_figure`."""
    user = int(split.example_preference[0])
    out = []
    for q in range(min(count, split.queries.shape[1])):
        a, b = split.queries[split.example_sequence[0], q]
        answer = ("prefers A", "prefers B", "has no preference")[int(split.choices(None)[0, q])]
        out.append((trajectories[a], trajectories[b],
                    f"Query {q + 1}: which do you prefer?  A user who wants {space.words(user)} {answer}."))
    return out
