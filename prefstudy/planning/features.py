"""Trajectory features behind the sub-preferences, each in [-1, 1].

A sub-preference value costs ``weight * feature(trajectory)`` with ``weight`` in [-1, 1]
(``no_preference`` has weight 0). Every feature is affine in indicator facts that hold at the
end of a plan::

    feature = offset + sum_i coefficient_i * [literal_i holds at the end]

which is what lets :mod:`prefstudy.planning.compile` turn a preference into soft goals: a positive
``weight * coefficient`` makes the literal's complement a soft goal, a negative one the literal.

Normalisations (R = 5 receptacles):

* ``receptacles_open`` = (open - closed) / R at the end: -1 all closed, +1 all open.
* ``receptacles_operated`` = 2 k / R - 1, k = receptacles opened or closed at least once.
* ``fruit_before_bowl`` = +1 when the fruit is placed before the bowl, -1 otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

from .kitchen import BOWL, FRUIT, RECEPTACLES, TARGETS, Episode, closed_fact, opened_fact
from .trajectory import Trajectory


@dataclass(frozen=True)
class Indicator:
    """One indicator term of a feature.

    Attributes:
        name: PDDL-safe identifier.
        literal: PDDL literal whose truth at the end sets the indicator.
        complement: the literal's negation, as a PDDL literal.
        coefficient: its weight in the feature.
        pddl3_true: PDDL3 constraint body that holds iff the indicator is 1.
        pddl3_false: PDDL3 constraint body that holds iff the indicator is 0.
        monitor: name of the monitor the compiled domain needs (or ``None``).
    """

    name: str
    literal: str
    complement: str
    coefficient: float
    pddl3_true: str
    pddl3_false: str
    monitor: str | None = None


def _lit(fact: tuple[str, ...]) -> str:
    return "(" + " ".join(fact) + ")"


def _receptacles_open(episode: Episode) -> tuple[float, list[Indicator]]:
    weight = 2.0 / len(RECEPTACLES)
    out = []
    for r in RECEPTACLES:
        opened, closed = _lit(opened_fact(r)), _lit(closed_fact(r))
        out.append(Indicator(f"open_{r}", opened, closed, weight, f"(at end {opened})", f"(at end {closed})"))
    return -1.0, out


def _receptacles_operated(episode: Episode) -> tuple[float, list[Indicator]]:
    weight = 2.0 / len(RECEPTACLES)
    out = []
    for r in RECEPTACLES:
        # "operated" = its state changed at some point; the PDDL3 form says so directly.
        initial, other = (opened_fact(r), closed_fact(r)) if r in episode.initially_open else (closed_fact(r), opened_fact(r))
        out.append(
            Indicator(
                f"operated_{r}",
                f"(operated {r})",
                f"(not (operated {r}))",
                weight,
                f"(sometime {_lit(other)})",
                f"(always {_lit(initial)})",
                monitor="operated",
            )
        )
    return -1.0, out


def _fruit_before_bowl(episode: Episode) -> tuple[float, list[Indicator]]:
    bowl_at = f"(at {BOWL} {TARGETS[BOWL]})"
    fruit_at = f"(at {FRUIT} {TARGETS[FRUIT]})"
    indicator = Indicator(
        "fruit_first",
        f"(first_placed {FRUIT})",
        f"(first_placed {BOWL})",
        2.0,
        f"(sometime-before {bowl_at} {fruit_at})",
        f"(sometime-before {fruit_at} {bowl_at})",
        monitor="first_placed",
    )
    return -1.0, [indicator]


FEATURES = {
    "receptacles_open": _receptacles_open,
    "receptacles_operated": _receptacles_operated,
    "fruit_before_bowl": _fruit_before_bowl,
}


def feature_indicators(feature: str, episode: Episode) -> tuple[float, list[Indicator]]:
    """The offset and indicator terms of ``feature`` for ``episode``."""
    return FEATURES[feature](episode)


def trajectory_features(trajectory: Trajectory) -> dict[str, float]:
    """The value of every feature for one trajectory (what the indicators above sum to)."""
    final = set(trajectory.steps[-1].state) if trajectory.steps else set()
    n_open = sum(f"opened_{'fridge' if r.startswith('fridge') else 'cab'}({r})" in final for r in RECEPTACLES)
    operated = {a[1][0] for a in trajectory.actions if a[0].startswith(("open_", "close_"))}
    places = [a[1][0] for a in trajectory.actions if a[0] == "place"]
    fruit_first = places and places[0] == FRUIT
    r = len(RECEPTACLES)
    return {
        "receptacles_open": (2 * n_open - r) / r,
        "receptacles_operated": 2 * len(operated) / r - 1,
        "fruit_before_bowl": 1.0 if fruit_first else -1.0,
    }

