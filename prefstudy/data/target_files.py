"""Stage 04's PMF target files: ``pmf_<level>_<split>.npz`` per noise level and split, written
from the dataset and read by training (notebooks 04 and 05)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.artifacts import atomic_save_npz, load_npz
from ..core.config import StudyConfig
from ..planning.preferences import PreferenceSpace
from .dataset import SPLITS, load_split
from .targets import group_ids, pmf_targets
from .users import beta_label


def build_pmf_targets(dataset_folder: Path, out_folder: Path, space: PreferenceSpace, config: StudyConfig) -> dict[str, dict]:
    """PMF targets of every split and noise level: ``pmf_<level>_<split>.npz`` with one array
    per head (``head0`` ...) and the group size of each example. Returns group-size stats."""
    stats: dict[str, dict] = {}
    for name in SPLITS:
        split = load_split(dataset_folder, name)
        queries = split.example_queries()
        values = space.value_indices[np.asarray(split.example_preference)]
        for beta in (None, *config.users.betas):
            group, size = group_ids(queries, split.choices(beta))
            heads = pmf_targets(group, values, space.head_sizes)
            example_size = size[group].astype(np.int32)
            atomic_save_npz(out_folder / f"pmf_{beta_label(beta)}_{name}.npz", group_size=example_size,
                            **{f"head{n}": h for n, h in enumerate(heads)})
            stats[f"{beta_label(beta)}/{name}"] = {"groups": int(len(size)), "singleton_fraction": float((example_size == 1).mean()),
                                                    "mean_group_size": float(example_size.mean())}
    return stats


def load_pmf(folder: Path, beta: float | None, split: str, n_heads: int) -> tuple[list[np.ndarray], np.ndarray]:
    """One split's PMF targets at ``beta``: a (M, |P^n|) array per head and each example's group size (M,)."""
    arrays = load_npz(Path(folder) / f"pmf_{beta_label(beta)}_{split}.npz")
    return [arrays[f"head{n}"] for n in range(n_heads)], arrays["group_size"]
