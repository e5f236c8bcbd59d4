"""The exact posterior over preferences: the Bayes-optimal reference.

The preference space is small, so with a uniform prior over P::

    P(V | S)  proportional to  prod_q P(c_q | xi_a, xi_b, V, beta)

with the choice model of :mod:`prefstudy.data.users` as the likelihood, summed in log space. For
the noise-free user (beta = None) the posterior is uniform over the consistent preferences;
when none is consistent (noisy data read as noise-free), uniform over all of P.
"""

from __future__ import annotations

import numpy as np

from .targets import answer_codes, consistent_mask
from .users import ChoiceModel

CHUNK = 32_768  # examples per step: bounds memory at (CHUNK, L, |P|, 3) floats


def log_likelihoods(queries: np.ndarray, choices: np.ndarray, costs: np.ndarray, beta: float, choice: ChoiceModel) -> np.ndarray:
    """log P(S | V) for every example and preference.

    Args:
        queries: shape (M, L, 2). choices: shape (M, L). costs: shape (T, |P|).
        choice: the choice model (its tau, kappa and kind).

    Returns:
        Array of shape (M, |P|).
    """
    out = np.empty((len(choices), costs.shape[1]))
    for start in range(0, len(choices), CHUNK):
        q = np.asarray(queries[start : start + CHUNK])
        c = np.asarray(choices[start : start + CHUNK], dtype=np.int64)
        probs = choice.probabilities(costs[q[..., 0]], costs[q[..., 1]], beta)  # (m, L, P, 3)
        picked = np.take_along_axis(probs, c[:, :, None, None], axis=3)[..., 0]  # (m, L, P)
        out[start : start + CHUNK] = np.log(np.maximum(picked, 1e-300)).sum(axis=1)
    return out


def exact_posterior(
    sequence_queries: np.ndarray, example_sequence: np.ndarray, choices: np.ndarray, costs: np.ndarray, beta: float | None,
    choice: ChoiceModel | float,
) -> np.ndarray:
    """P(V | S) for every example.

    Args:
        sequence_queries: shape (n_seq, L, 2), the split's query sequences.
        example_sequence: shape (M,), each example's sequence.
        choices: shape (M, L).
        costs: shape (T, |P|).
        beta: the likelihood's rationality (``None``: noise-free).
        choice: the choice model; a bare float is tau of the three-outcome model with kappa = 1.

    Returns:
        Array of shape (M, |P|), rows summing to 1.
    """
    choice = choice if isinstance(choice, ChoiceModel) else ChoiceModel(tau=float(choice))
    if beta is None:
        mask = consistent_mask(answer_codes(sequence_queries, costs, choice.tau), example_sequence, choices).astype(np.float64)
        mask[mask.sum(axis=1) == 0] = 1.0
        return mask / mask.sum(axis=1, keepdims=True)
    log_post = log_likelihoods(sequence_queries[example_sequence], choices, costs, beta, choice)
    log_post -= log_post.max(axis=1, keepdims=True)
    post = np.exp(log_post)
    return post / post.sum(axis=1, keepdims=True)


def marginals(posterior: np.ndarray, value_indices: np.ndarray, head_sizes: tuple[int, ...]) -> list[np.ndarray]:
    """Per-head marginals of a posterior over preferences.

    Args:
        posterior: shape (M, |P|). value_indices: shape (|P|, N).

    Returns:
        N arrays, array n of shape (M, |P^n|).
    """
    out = []
    for n, k in enumerate(head_sizes):
        onehot = np.eye(k)[value_indices[:, n]]  # (|P|, k)
        out.append((posterior @ onehot).astype(np.float32))
    return out


def map_preference(posterior: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
    """The Bayes-optimal prediction: the most probable preference. Shape (M, |P|) -> (M,).

    Ties (common without noise: the whole consistent set is equally probable) go to the
    first preference, or, with ``rng``, to a uniformly random one of the tied — which keeps
    the prediction optimal in expectation whatever the order of the preference ids.
    """
    if rng is None:
        return np.argmax(posterior, axis=1)
    best = posterior >= posterior.max(axis=1, keepdims=True) * (1 - 1e-9)
    return np.argmax(best * rng.random(posterior.shape), axis=1)
