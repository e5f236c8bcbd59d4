"""Baselines that do not learn: Perfectly Rational (PR) and uniform chance."""

from __future__ import annotations

import numpy as np


def perfectly_rational(consistent: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The paper's PR baseline: a random preference among those consistent with all queries.

    A preference is consistent with S when its noise-free answers to S's pairs equal S's
    choices (the consistency of the PMF targets). Noisy sequences can have no consistent
    preference; PR then draws uniformly from all preferences.

    Args:
        consistent: shape (M, |P|), boolean (:func:`prefstudy.data.targets.consistent_mask`).

    Returns:
        Array of shape (M,): the drawn preference ids.
    """
    mask = np.asarray(consistent, dtype=bool).copy()
    mask[~mask.any(axis=1)] = True
    # the k-th consistent preference, with k uniform in [0, count)
    counts = mask.sum(axis=1)
    k = np.floor(rng.random(len(mask)) * counts).astype(np.int64)
    ranks = np.cumsum(mask, axis=1) - 1
    return np.argmax(mask & (ranks == k[:, None]), axis=1)


def uniform_chance(n_examples: int, n_preferences: int, rng: np.random.Generator) -> np.ndarray:
    """A uniformly random preference for each example. Shape (M,)."""
    return rng.integers(n_preferences, size=n_examples)
