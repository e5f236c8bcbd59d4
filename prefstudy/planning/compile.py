"""Compile a user's preference (PDDL3 soft constraints) into a classical problem with action costs.

Each sub-preference value costs ``weight * feature`` and each feature is affine in indicator
facts (:mod:`prefstudy.planning.features`), so a preference is a set of soft goals: for every indicator
with ``weight * coefficient > 0`` the indicator's complement is a soft goal, for ``< 0`` the
indicator itself, worth ``|weight * coefficient|`` preference units. The soft goals then go
through the standard end-phase compilation (collect/forgo actions, :func:`pddl.domain_pddl`),
with monitor predicates for the temporal ones (``sometime``, ``always``, ``sometime-before``).

The compiled plan cost is therefore ``scale * (path cost + W * (cost_V(plan) + const))``:
optimal plans minimise the user's preference cost first (``W`` is large), then the distance.
Planner costs are integers: ``cost_scale`` units per metre (navigation is rounded up).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..core.config import PlannerConfig, StudyConfig
from .features import feature_indicators
from .kitchen import STEP_COST, Episode, generate_episodes
from .pddl import SoftGoal, domain_pddl, pddl3_problem, problem_pddl
from .preferences import PreferenceSpace


@dataclass(frozen=True)
class PlanningTask:
    """One problem for the planner: an episode under one preference (or the base task).

    Attributes:
        episode: the episode.
        preference: preference id, or ``-1`` for the base task (no soft constraints).
        domain: compiled classical domain text.
        problem: compiled classical problem text.
    """

    episode: Episode
    preference: int
    domain: str
    problem: str
    tag: str = ""  # names a task that is neither a preference nor the base task (an expected-cost task)

    @property
    def label(self) -> str:
        if self.tag:
            return f"{self.episode.name}/{self.tag}"
        return f"{self.episode.name}/{'base' if self.preference < 0 else f'p{self.preference:02d}'}"


def soft_goals(episode: Episode, space: PreferenceSpace, preference: int, planner: PlannerConfig) -> tuple[SoftGoal, ...]:
    """The soft goals that stand for ``preference`` in ``episode``."""
    return weighted_soft_goals(episode, space, space.weights[preference], planner.preference_weight * planner.cost_scale)


def weighted_soft_goals(episode: Episode, space: PreferenceSpace, weights, units: float) -> tuple[SoftGoal, ...]:
    """The soft goals of a weight vector of shape (N,) (a preference's, or a mix of them),
    ``units`` planner cost units per unit of preference cost, rounded to integers."""
    goals = []
    for n, (sub, weight) in enumerate(zip(space.sub_preferences, weights)):
        _, indicators = feature_indicators(sub.feature, episode)
        for ind in indicators:
            c = float(weight) * ind.coefficient
            if c == 0:
                continue
            wants_true = c < 0
            goals.append(
                SoftGoal(
                    name=f"p{n}_{'' if wants_true else 'not_'}{ind.name}",
                    literal=ind.literal if wants_true else ind.complement,
                    complement=ind.complement if wants_true else ind.literal,
                    weight=round(abs(c) * units),
                    pddl3=ind.pddl3_true if wants_true else ind.pddl3_false,
                    monitor=ind.monitor,
                )
            )
    return tuple(goals)


def step_cost_units(planner: PlannerConfig) -> int:
    return round(STEP_COST * planner.cost_scale)


def planning_task(episode: Episode, space: PreferenceSpace, preference: int, planner: PlannerConfig) -> PlanningTask:
    """The compiled classical task (``preference=-1``: the base task)."""
    goals = soft_goals(episode, space, preference, planner) if preference >= 0 else ()
    step = step_cost_units(planner)
    return PlanningTask(
        episode,
        preference,
        domain_pddl(step, goals),
        problem_pddl(episode, planner.cost_scale, goals),
    )


def expected_cost_task(episode: Episode, space: PreferenceSpace, counts, planner: PlannerConfig, tag: str) -> PlanningTask:
    """The task whose plans minimise the posterior-expected cost, in exact integers.

    ``counts`` (shape (|P|,), integers summing to K) is a posterior rounded to multiples of
    1/K. The objective K * (path + W * sum_p counts_p / K * cost_p) = K * path + W * sum_p
    counts_p * cost_p has integer costs wherever the one-preference compile has them (each
    preference's soft-goal weights are integers), so the rounding to 1/K is the only
    approximation. Every cost is then divided by gcd(K, soft-goal weights): a one-hot
    posterior gives exactly :func:`planning_task`'s problem (the same text, hence the same
    cached plan).
    """
    import math

    import numpy as np

    counts = np.asarray(counts, dtype=np.int64)
    units = planner.preference_weight * planner.cost_scale
    goals = weighted_soft_goals(episode, space, counts @ space.weights, units)
    multiplier = math.gcd(int(counts.sum()), *(g.weight for g in goals))
    scale = int(counts.sum()) // multiplier
    goals = tuple(dataclasses.replace(g, weight=g.weight // multiplier) for g in goals)
    return PlanningTask(episode, -1, domain_pddl(step_cost_units(planner) * scale, goals),
                        problem_pddl(episode, planner.cost_scale, goals, cost_multiplier=scale), tag)


def pddl3_task(episode: Episode, space: PreferenceSpace, preference: int, planner: PlannerConfig) -> tuple[str, str]:
    """The PDDL3 domain and problem (soft constraints as ``preference``), as OPTIC would read them."""
    goals = soft_goals(episode, space, preference, planner)
    return (
        domain_pddl(step_cost_units(planner), pddl3=True),
        pddl3_problem(episode, planner.cost_scale, goals),
    )


def study_episodes(config: StudyConfig) -> tuple[Episode, ...]:
    """The config's episodes: the explicit ``initially_open`` lists, or ``count`` seeded ones."""
    explicit = config.episodes.initially_open
    if explicit is not None:
        return tuple(Episode(f"ep{i:02d}", tuple(subset)) for i, subset in enumerate(explicit))
    return generate_episodes(config.episodes.count, config.episodes.seed)
