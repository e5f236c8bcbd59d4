"""Simulated users: the noise-free and the noisy-rational (Boltzmann) choice model.

A query shows trajectories a and b; the choice is coded ``A`` (a preferred), ``B`` (b
preferred) or ``NONE`` (no preference). The noisy model has three outcomes::

    P(a)    = sigmoid(beta * (cost_b - cost_a - tau))
    P(b)    = sigmoid(beta * (cost_a - cost_b - tau))
    P(none) = 1 - P(a) - P(b)

As beta -> infinity it becomes the noise-free choice (the cheaper one, "no preference" within
tau); with tau = 0 it is two-option Boltzmann, P(xi) proportional to exp(-beta * cost(xi)),
the paper's model. The same function is the likelihood of the exact posterior (notebook 04).
"""

from __future__ import annotations

import numpy as np

A, B, NONE = 0, 1, 2
CHOICE_NAMES = ("a preferred", "b preferred", "no preference")


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # stable for large |x|


def choice_probabilities(cost_a: np.ndarray, cost_b: np.ndarray, beta: float | None, tau: float) -> np.ndarray:
    """Probabilities of the three choices.

    Args:
        cost_a: costs of trajectory a, any shape S.
        cost_b: costs of trajectory b, shape broadcastable with S.
        beta: rationality; ``None`` is the noise-free user (beta = infinity).
        tau: indifference margin, >= 0.

    Returns:
        Array of shape S + (3,): P(a), P(b), P(no preference); rows sum to 1.
    """
    diff = np.asarray(cost_b, dtype=np.float64) - np.asarray(cost_a, dtype=np.float64)
    if beta is None:
        p_a = (diff > tau).astype(np.float64)
        p_b = (diff < -tau).astype(np.float64)
    else:
        p_a = _sigmoid(beta * (diff - tau))
        p_b = _sigmoid(beta * (-diff - tau))
    return np.stack([p_a, p_b, np.clip(1.0 - p_a - p_b, 0.0, 1.0)], axis=-1)


def noise_free_choices(cost_a: np.ndarray, cost_b: np.ndarray, tau: float) -> np.ndarray:
    """The noise-free choice codes, shape of the broadcast inputs, dtype int8."""
    diff = np.asarray(cost_b, dtype=np.float64) - np.asarray(cost_a, dtype=np.float64)
    return np.where(diff > tau, A, np.where(diff < -tau, B, NONE)).astype(np.int8)


def sample_choices(cost_a: np.ndarray, cost_b: np.ndarray, beta: float, tau: float, rng: np.random.Generator) -> np.ndarray:
    """Noisy-rational choices drawn from :func:`choice_probabilities`, dtype int8."""
    probs = choice_probabilities(cost_a, cost_b, beta, tau)
    u = rng.random(probs.shape[:-1])
    return np.where(u < probs[..., A], A, np.where(u < probs[..., A] + probs[..., B], B, NONE)).astype(np.int8)


def beta_label(beta: float | None) -> str:
    """``"none"`` for the noise-free user (the paper's beta = ∅), else e.g. ``"10"``, ``"0.5"``."""
    return "none" if beta is None else f"{beta:g}"
