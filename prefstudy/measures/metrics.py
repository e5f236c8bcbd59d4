"""Evaluation measures (pure numpy): TPR, AOR, per-head accuracy, bootstrap intervals.

TPR counts a prediction correct only when every sub-preference value is right, i.e. the
predicted preference id equals the true one. AOR counts a prediction accepted when it is
consistent with the *noise-free* answers of the true preference to the same pairs.
"""

from __future__ import annotations

import numpy as np


def correct(predicted: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Per-example TPR indicator. Shapes (M,), (M,) -> bool (M,)."""
    return np.asarray(predicted) == np.asarray(true)


def accepted(predicted: np.ndarray, true: np.ndarray, example_sequence: np.ndarray, codes: np.ndarray) -> np.ndarray:
    """Per-example AOR indicator.

    Args:
        predicted: shape (M,), predicted preference ids.
        true: shape (M,), true preference ids.
        example_sequence: shape (M,), each example's sequence.
        codes: shape (n_seq, |P|), noise-free answer codes (:func:`prefstudy.data.targets.answer_codes`).

    Returns:
        Boolean array of shape (M,).
    """
    return codes[example_sequence, predicted] == codes[example_sequence, true]


def true_positive_rate(predicted: np.ndarray, true: np.ndarray) -> float:
    """Fraction of examples whose whole preference is predicted right."""
    return float(correct(predicted, true).mean())


def accepted_output_rate(predicted: np.ndarray, true: np.ndarray, example_sequence: np.ndarray, codes: np.ndarray) -> float:
    """Fraction of predictions consistent with the true preference's noise-free answers."""
    return float(accepted(predicted, true, example_sequence, codes).mean())


def head_accuracy(predicted: np.ndarray, true: np.ndarray, value_indices: np.ndarray) -> np.ndarray:
    """Per-head accuracy. ``value_indices`` shape (|P|, N) -> array of shape (N,)."""
    return (value_indices[predicted] == value_indices[true]).mean(axis=0)


def bootstrap_interval(
    hits: np.ndarray, example_sequence: np.ndarray, rng: np.random.Generator, draws: int = 1000, level: float = 0.95
) -> tuple[float, float, float]:
    """Mean of ``hits`` and its bootstrap interval, resampling query sequences.

    The examples of one sequence share its pairs and are dependent, so whole sequences are
    resampled (a cluster bootstrap), not examples.

    Args:
        hits: shape (M,), per-example 0/1 (or real) values.
        example_sequence: shape (M,), the sequence of each example.

    Returns:
        (estimate, low, high).
    """
    hits = np.asarray(hits, dtype=np.float64)
    _, seq = np.unique(example_sequence, return_inverse=True)
    sums = np.bincount(seq, weights=hits)
    counts = np.bincount(seq).astype(np.float64)
    n = len(sums)
    stats = []
    for start in range(0, draws, 100):  # chunks bound memory at 100 x n_seq
        weights = rng.multinomial(n, np.full(n, 1.0 / n), size=min(100, draws - start))
        stats.append((weights @ sums) / (weights @ counts))
    stats = np.concatenate(stats)
    alpha = (1 - level) / 2
    return float(hits.mean()), float(np.quantile(stats, alpha)), float(np.quantile(stats, 1 - alpha))
