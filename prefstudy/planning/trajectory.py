"""Trajectories: plans mapped back to Habitat's vocabulary, replayed, validated and stored.

A trajectory is a sequence of steps ``{"cost", "action": [skill, args], "state": [true
predicates]}``, the shape of the JSON trajectories in the authors' Habitat fork; the JSON
form uses Habitat's entity names (``bowl_target|0``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import PlanningError, PrefstudyError
from .kitchen import (
    Episode,
    State,
    apply_action,
    containing_receptacle,
    habitat_name,
    is_goal,
    pddl_name,
    robot_location,
)

Action = tuple[str, tuple[str, ...]]
END_PHASE_PREFIXES = ("end_phase", "collect_", "forgo_")


@dataclass(frozen=True)
class Step:
    """One step: the Habitat-vocabulary action, its cost, and the true facts after it."""

    action: Action
    cost: float
    state: tuple[str, ...]


@dataclass(frozen=True)
class Trajectory:
    """A plan for one episode, replayed in the symbolic kitchen."""

    episode: str
    steps: tuple[Step, ...]

    @property
    def actions(self) -> tuple[Action, ...]:
        return tuple(s.action for s in self.steps)

    @property
    def cost(self) -> float:
        return float(sum(s.cost for s in self.steps))

    def __len__(self) -> int:
        return len(self.steps)


def fact_string(fact: tuple[str, ...], habitat: bool = False) -> str:
    name = habitat_name if habitat else (lambda x: x)
    return f"{fact[0]}({','.join(name(a) for a in fact[1:])})"


def to_habitat_vocabulary(plan: tuple[Action, ...]) -> tuple[Action, ...]:
    """Drop the compilation's end phase and helper parameters (``?from``, pick's receptacle)."""
    out = []
    for name, args in plan:
        if name.startswith(END_PHASE_PREFIXES):
            continue
        if name.startswith("nav"):
            args = args[1:]
        elif name == "pick":
            args = (args[0], args[2])
        elif name == "place_first":
            name = "place"
        out.append((name, args))
    return tuple(out)


def replay(episode: Episode, actions: tuple[Action, ...], label: str = "plan") -> Trajectory:
    """Replay Habitat-vocabulary actions from the episode's initial state to the goal.

    Raises:
        PlanningError: naming the episode, the plan and the first failing step.
    """
    state = episode.initial_state()
    steps = []
    for i, action in enumerate(actions, 1):
        try:
            state, cost = apply_action(state, action)
        except PlanningError as error:
            raise PlanningError(f"episode {episode.name}, {label}, step {i} {action[0]}{action[1]}: {error}") from None
        steps.append(Step(action, cost, tuple(sorted(fact_string(f) for f in state))))
    if not is_goal(state):
        raise PlanningError(f"episode {episode.name}, {label}: ends after {len(actions)} steps without reaching the goal")
    return Trajectory(episode.name, tuple(steps))


def ground_for_pddl(episode: Episode, actions: tuple[Action, ...]) -> tuple[Action, ...]:
    """Inverse of :func:`to_habitat_vocabulary` on the base domain: re-insert ``?from`` and
    pick's receptacle from the replayed states."""
    state: State = episode.initial_state()
    out = []
    for name, args in actions:
        if name.startswith("nav"):
            grounded = (name, (robot_location(state), *args))
        elif name == "pick":
            grounded = (name, (args[0], containing_receptacle(state, args[0]) or "?", args[1]))
        else:
            grounded = (name, args)
        out.append(grounded)
        state, _ = apply_action(state, (name, args))
    return tuple(out)


def trajectory_to_json(trajectory: Trajectory) -> list[dict]:
    """The authors' fork's JSON form (Habitat entity names)."""
    return [
        {"cost": s.cost, "action": [s.action[0], [habitat_name(a) for a in s.action[1]]],
         "state": [_habitat_fact(f) for f in s.state]}
        for s in trajectory.steps
    ]


def _habitat_fact(fact: str) -> str:
    name, args = fact[:-1].split("(", 1)
    return f"{name}({','.join(habitat_name(a) for a in args.split(','))})"


def write_trajectory_json(path: Path, trajectory: Trajectory) -> None:
    from ..core.artifacts import atomic_write_text

    atomic_write_text(Path(path), json.dumps(trajectory_to_json(trajectory), indent=1) + "\n")


def read_trajectory_json(path: Path, episode: Episode) -> Trajectory:
    """Read a JSON trajectory and replay it (its recorded states are checked against the replay).

    Raises:
        PrefstudyError: naming the file, the step and what is wrong.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise PrefstudyError(f"{path}: trajectory file not found") from None
    except json.JSONDecodeError as error:
        raise PrefstudyError(f"{path}: not valid JSON ({error.msg}, line {error.lineno})") from None
    if not isinstance(data, list):
        raise PrefstudyError(f"{path}: expected a JSON list of steps {{cost, action, state}}")
    actions = []
    for i, step in enumerate(data, 1):
        ok = isinstance(step, dict) and isinstance(step.get("action"), list) and len(step["action"]) == 2
        if not ok or not isinstance(step["action"][1], list):
            raise PrefstudyError(f"{path}: step {i}: expected {{\"cost\", \"action\": [skill, [args]], \"state\"}}")
        actions.append((str(step["action"][0]), tuple(pddl_name(str(a)) for a in step["action"][1])))
    trajectory = replay(episode, tuple(actions), label=str(path))
    for i, (step, replayed) in enumerate(zip(data, trajectory.steps), 1):
        recorded = step.get("state")
        if recorded is not None and sorted(pddl_name(f) for f in recorded) != list(replayed.state):
            raise PrefstudyError(f"{path}: step {i}: recorded state differs from the replayed one")
    return trajectory
