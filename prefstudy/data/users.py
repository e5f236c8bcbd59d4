"""Simulated users: the noise-free and the noisy-rational (Boltzmann) choice models.

A query shows trajectories a and b; the choice is coded ``A`` (a preferred), ``B`` (b
preferred) or ``NONE`` (no preference). The noise-free user picks the cheaper trajectory, and
"no preference" when the costs differ by at most tau. Noisy users see the costs scaled by
kappa (``users.kappa``, the unstated scale of the paper's costs, fitted to its PR column in
notebook 03), and follow one of two models (``users.choice_model``):

``three_outcome`` (ours)::

    P(a)    = sigmoid(beta * kappa * (cost_b - cost_a - tau))
    P(b)    = sigmoid(beta * kappa * (cost_a - cost_b - tau))
    P(none) = 1 - P(a) - P(b)

As beta -> infinity it becomes the noise-free choice; tau is in cost units, so kappa leaves
the noise-free user alone.

``boltzmann_two`` (the paper's literal P(xi) proportional to exp(-beta * cost(xi)) over the two
shown trajectories)::

    P(a) = sigmoid(beta * kappa * (cost_b - cost_a)),  P(b) = 1 - P(a),  P(none) = 0

A noisy user of this model never says "no preference": an equal-cost pair is a fair coin,
because that is what the formula gives for two options; only the noise-free user (the
paper's "no noise") answers ties with "no preference".

The same function is the likelihood of the exact posterior (notebook 04).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

A, B, NONE = 0, 1, 2
CHOICE_NAMES = ("a preferred", "b preferred", "no preference")


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))  # stable for large |x|


CHOICE_MODELS = ("three_outcome", "boltzmann_two")


@dataclass(frozen=True)
class ChoiceModel:
    """The users' choice model with its cost scale resolved (stage 03 writes it to
    ``choice_model.json``; every later stage reads it, so posterior, PMFs and PR use the model
    that generated the data)."""

    tau: float = 0.1
    kappa: float = 1.0
    kind: str = "three_outcome"

    def __str__(self) -> str:
        return f"{self.kind.replace('_', '-')} choice model, κ = {self.kappa:.3f}, τ = {self.tau:g}"

    def probabilities(self, cost_a: np.ndarray, cost_b: np.ndarray, beta: float | None) -> np.ndarray:
        """:func:`choice_probabilities` of this model, shape S + (3,)."""
        return choice_probabilities(cost_a, cost_b, beta, self.tau, self.kappa, self.kind)


def choice_probabilities(cost_a: np.ndarray, cost_b: np.ndarray, beta: float | None, tau: float,
                         kappa: float = 1.0, model: str = "three_outcome") -> np.ndarray:
    """Probabilities of the three choices.

    Args:
        cost_a: costs of trajectory a, any shape S.
        cost_b: costs of trajectory b, shape broadcastable with S.
        beta: rationality; ``None`` is the noise-free user (beta = infinity).
        tau: indifference margin, >= 0, in cost units.
        kappa: the cost scale noisy users see (> 0).
        model: ``three_outcome`` or ``boltzmann_two`` (see the module docstring).

    Returns:
        Array of shape S + (3,): P(a), P(b), P(no preference); rows sum to 1.
    """
    diff = np.asarray(cost_b, dtype=np.float64) - np.asarray(cost_a, dtype=np.float64)
    if beta is None:
        p_a = (diff > tau).astype(np.float64)
        p_b = (diff < -tau).astype(np.float64)
    elif model == "boltzmann_two":
        p_a = _sigmoid(beta * kappa * diff)
        p_b = 1.0 - p_a
    else:
        scale = beta * kappa if kappa != 1.0 else beta  # kappa = 1 gives the very same floats as before it existed
        p_a = _sigmoid(scale * (diff - tau))
        p_b = _sigmoid(scale * (-diff - tau))
    return np.stack([p_a, p_b, np.clip(1.0 - p_a - p_b, 0.0, 1.0)], axis=-1)


def noise_free_choices(cost_a: np.ndarray, cost_b: np.ndarray, tau: float) -> np.ndarray:
    """The noise-free choice codes, shape of the broadcast inputs, dtype int8."""
    diff = np.asarray(cost_b, dtype=np.float64) - np.asarray(cost_a, dtype=np.float64)
    return np.where(diff > tau, A, np.where(diff < -tau, B, NONE)).astype(np.int8)


def sample_choices(cost_a: np.ndarray, cost_b: np.ndarray, beta: float, tau: float, rng: np.random.Generator,
                   kappa: float = 1.0, model: str = "three_outcome") -> np.ndarray:
    """Noisy-rational choices drawn from :func:`choice_probabilities`, dtype int8."""
    probs = choice_probabilities(cost_a, cost_b, beta, tau, kappa, model)
    return choices_from_uniforms(probs, rng.random(probs.shape[:-1]))


def choices_from_uniforms(probs: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Choices by inversion: probs shape S + (3,), uniforms shape S -> int8 codes of shape S.
    Fixed uniforms give common random numbers (the smooth curves of the kappa calibration)."""
    return np.where(u < probs[..., A], A, np.where(u < probs[..., A] + probs[..., B], B, NONE)).astype(np.int8)


def beta_label(beta: float | None) -> str:
    """``"none"`` for the noise-free user (the paper's beta = ∅), else e.g. ``"10"``, ``"0.5"``."""
    return "none" if beta is None else f"{beta:g}"


def beta_levels(betas) -> tuple[str, ...]:
    """A study's noise levels as labels: the noise-free user's, then ``users.betas``'."""
    return ("none", *(beta_label(b) for b in betas))


def parse_beta(text: str) -> float | None:
    """The inverse of :func:`beta_label`: ``"none"`` is the noise-free user, else a beta > 0.

    Raises:
        PrefstudyError: for anything else, naming the value.
    """
    from ..core.errors import PrefstudyError

    if str(text).strip().lower() in ("none", "∅"):
        return None
    try:
        beta = float(text)
    except ValueError:
        beta = float("nan")
    if not beta > 0 or beta == float("inf"):
        raise PrefstudyError(f"assumed_beta {text!r}: give a number > 0, or 'none' for the noise-free user")
    return beta
