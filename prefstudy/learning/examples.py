"""What a training run is fed: one split's inputs and targets (:class:`Examples`), and which
of them make each batch (:class:`BatchPlan`, ``training.sampling``)."""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np
import torch


@dataclass(frozen=True)
class Examples:
    """Inputs and targets of one split.

    Attributes:
        queries: shape (M, L, 2) trajectory ids. choices: shape (M, L).
        targets: N arrays, array n of shape (M, |P^n|) (one-hot or a PMF).
        values: shape (M, N), the true sub-preference values (for selection by TPR).
        sequence: shape (M,), each example's sequence; derived from ``queries``, so not part
            of the fingerprint.
    """

    queries: np.ndarray
    choices: np.ndarray
    targets: list[np.ndarray]
    values: np.ndarray
    sequence: np.ndarray | None = None  # shape (M,), each example's query sequence (for sampling by sequence)

    def __len__(self) -> int:
        return len(self.choices)

    def fingerprint(self) -> str:
        """SHA-256 of every input and target (a checkpoint resumes only on the same data)."""
        digest = hashlib.sha256()
        for array in (self.queries, self.choices, *self.targets, self.values):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def batch(self, index: np.ndarray, device: str) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        q = torch.as_tensor(np.asarray(self.queries[index], dtype=np.int64), device=device)
        c = torch.as_tensor(np.asarray(self.choices[index], dtype=np.int64), device=device)
        t = [torch.as_tensor(np.asarray(h[index], dtype=np.float32), device=device) for h in self.targets]
        return q, c, t


class BatchPlan:
    """Which examples make each training batch (``training.sampling``).

    ``examples``: a permutation of the examples, cut into batches (independent draws).
    ``sequences``: a permutation of the query sequences; each batch holds every example of
    ``batch_size // group`` whole sequences (group: examples per sequence, all the split's
    preferences answering it at beta_train). An epoch still visits every example once and the
    expected gradient is the same, but the examples of a batch share their queries, so its
    gradient varies more than one of independent draws — and the paper architecture's first
    layer can be computed once per sequence (:meth:`PreferenceNet.forward_shared`).
    """

    def __init__(self, data: Examples, batch_size: int, sampling: str) -> None:
        self.sampling = sampling
        if sampling == "sequences":
            if data.sequence is None:
                raise ValueError("sampling by sequences needs each example's sequence")
            order = np.argsort(np.asarray(data.sequence), kind="stable")
            _, starts, counts = np.unique(np.asarray(data.sequence)[order], return_index=True, return_counts=True)
            self.order, self.starts, self.counts = order, starts, counts
            self.per_batch = max(1, batch_size // int(counts.max()))
            self.units = len(starts)
        else:
            self.per_batch, self.units = batch_size, len(data)

    @property
    def steps_per_epoch(self) -> int:
        return math.ceil(self.units / self.per_batch)

    def batch(self, perm: np.ndarray, position: int) -> np.ndarray:
        """The example ids of batch ``position`` of an epoch whose units are permuted by ``perm``."""
        units = perm[position * self.per_batch : (position + 1) * self.per_batch]
        if self.sampling != "sequences":
            return units
        return np.concatenate([self.order[self.starts[u] : self.starts[u] + self.counts[u]] for u in units])
