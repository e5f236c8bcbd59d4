"""A symbolic model of Habitat-Lab's ReplicaCAD ``set_table`` task.

Entities, predicates and actions follow Habitat-Lab's ``replica_cad.yaml`` domain and the
``set_table.yaml`` task. PDDL names are lower case (Fast Downward lower-cases names) and
``|`` is replaced by ``_``; :func:`habitat_name` maps them back.

Facts are tuples ``(predicate, arg1, ...)``; a state is a frozenset of facts. The simulator
here is ``prefstudy``'s own implementation of the action semantics, written independently of
the PDDL text in :mod:`prefstudy.planning.pddl`, so that replaying a planner's plan checks both.

The 2-D positions (metres, the floor plane of ``apt_0``) are assumed: only the fridge's
position is published by Habitat; the counter, drawers and table are placed plausibly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import PlanningError, PrefstudyError

ROBOT = "robot_0"
START = "robot_start"
FRIDGE = "fridge_push_point"
CABS = ("cab_push_point_4", "cab_push_point_5", "cab_push_point_6", "cab_push_point_7")
RECEPTACLES = (FRIDGE, *CABS)
BOWL = "bowl_target_0"
FRUIT = "fruit_target_1"
OBJECTS = (BOWL, FRUIT)
TARGETS = {BOWL: "target_bowl_target_0", FRUIT: "target_fruit_target_1"}
GOALS = tuple(TARGETS.values())
# Where each object starts (Habitat: the bowl in drawer_right_top = marker 5, the apple in
# the fridge).
OBJECT_START = {BOWL: "cab_push_point_5", FRUIT: FRIDGE}

# Assumed floor-plane positions in metres. The fridge is Habitat's (x, z) = (-2.178, 3.230);
# the drawers sit side by side along the counter; the table is across the kitchen.
POSITIONS: dict[str, tuple[float, float]] = {
    START: (0.0, 1.0),
    FRIDGE: (-2.178, 3.230),
    "cab_push_point_7": (-1.30, 3.40),
    "cab_push_point_6": (-0.75, 3.40),
    "cab_push_point_5": (-0.20, 3.40),
    "cab_push_point_4": (0.35, 3.40),
    BOWL: (-0.20, 3.25),
    FRUIT: (-2.00, 3.05),
    "target_bowl_target_0": (1.20, 0.40),
    "target_fruit_target_1": (1.60, 0.70),
}
LOCATIONS = tuple(POSITIONS)


def habitat_name(name: str) -> str:
    """Habitat-Lab's spelling of a PDDL entity name (``target_bowl_target_0`` -> ``TARGET_bowl_target|0``)."""
    for obj in OBJECTS:
        habitat_obj = obj[: obj.rfind("_")] + "|" + obj[obj.rfind("_") + 1 :]
        if name == obj:
            return habitat_obj
        if name == TARGETS[obj]:
            return "TARGET_" + habitat_obj
    return name


def pddl_name(name: str) -> str:
    """Inverse of :func:`habitat_name`."""
    return name.replace("|", "_").lower()


def is_fridge(receptacle: str) -> bool:
    return receptacle == FRIDGE


def opened_fact(receptacle: str) -> tuple[str, str]:
    return ("opened_fridge" if is_fridge(receptacle) else "opened_cab", receptacle)


def closed_fact(receptacle: str) -> tuple[str, str]:
    return ("closed_fridge" if is_fridge(receptacle) else "closed_cab", receptacle)


STEP_COST = 1.0  # every skill's fixed cost; navigation adds the distance travelled (m)


def distance(source: str, target: str) -> float:
    """Euclidean floor-plane distance between two entities, in metres."""
    (x0, y0), (x1, y1) = POSITIONS[source], POSITIONS[target]
    return float(np.hypot(x1 - x0, y1 - y0))


def nav_cost(source: str, target: str) -> float:
    """Cost of navigating from ``source`` to ``target``: one step plus the distance.

    The authors' Habitat fork used the squared distance; it breaks the triangle inequality
    (two short hops cost less than one long one), so optimal plans zig-zag through every
    drawer on the way. The Euclidean distance keeps plans direct.
    """
    return STEP_COST + distance(source, target)


Fact = tuple[str, ...]
State = frozenset[Fact]


@dataclass(frozen=True)
class Episode:
    """One problem instance: which receptacles start open.

    Attributes:
        name: e.g. ``ep00``.
        initially_open: receptacles whose door or drawer starts open.
    """

    name: str
    initially_open: tuple[str, ...]

    def __post_init__(self) -> None:
        unknown = [r for r in self.initially_open if r not in RECEPTACLES]
        if unknown:
            raise PrefstudyError(
                f"episode {self.name}: unknown receptacle {unknown[0]!r}; "
                f"allowed: {', '.join(RECEPTACLES)}"
            )

    def initial_state(self) -> State:
        facts: set[Fact] = {("not_holding", ROBOT), ("robot_at", START, ROBOT)}
        for obj, receptacle in OBJECT_START.items():
            facts.add(("in", obj, receptacle))
        for receptacle in RECEPTACLES:
            opened = receptacle in self.initially_open
            facts.add(opened_fact(receptacle) if opened else closed_fact(receptacle))
        return frozenset(facts)


def generate_episodes(count: int, seed: int) -> tuple[Episode, ...]:
    """``count`` episodes with distinct random sets of initially open receptacles.

    Episode 0 is Habitat's own: every receptacle closed.
    """
    rng = np.random.default_rng(seed)
    subsets = [()]
    candidates = [
        tuple(r for r, bit in zip(RECEPTACLES, format(mask, "05b")) if bit == "1")
        for mask in range(1, 2 ** len(RECEPTACLES))
    ]
    order = rng.permutation(len(candidates))
    subsets += [candidates[i] for i in order[: max(count - 1, 0)]]
    return tuple(Episode(f"ep{i:02d}", subset) for i, subset in enumerate(subsets[:count]))


def is_goal(state: State) -> bool:
    """The hard goal: both objects at their targets, the hand empty."""
    return all(("at", obj, TARGETS[obj]) in state for obj in OBJECTS) and (
        ("not_holding", ROBOT) in state
    )


def robot_location(state: State) -> str:
    (location,) = [f[1] for f in state if f[0] == "robot_at"]
    return location


def containing_receptacle(state: State, obj: str) -> str | None:
    found = [f[2] for f in state if f[0] == "in" and f[1] == obj]
    return found[0] if found else None


def is_open(state: State, receptacle: str) -> bool:
    return opened_fact(receptacle) in state


# Action signatures in Habitat's vocabulary (the robot is always the last argument).
ACTIONS = (
    "nav",
    "nav_to_receptacle",
    "nav_to_receptacle_by_name",
    "pick",
    "place",
    "open_cab",
    "close_cab",
    "open_cab_by_name",
    "close_cab_by_name",
    "open_fridge",
    "close_fridge",
    "open_fridge_by_name",
    "close_fridge_by_name",
)


def _holds_no_target(state: State, receptacle: str) -> bool:
    return not any(f[0] == "in" and f[2] == receptacle for f in state)


def _require(condition: bool, what: str) -> None:
    if not condition:
        raise PlanningError(what)


def _navigate(state: State, name: str, args: tuple[str, ...], facts: set, here: str) -> float:
    target = args[0]
    _require(target in POSITIONS, f"{name}: unknown entity {target!r}")
    if name == "nav":
        _require(target not in RECEPTACLES, f"nav: {target} is a receptacle (use nav_to_receptacle)")
        _require(("holding", target, ROBOT) not in state, f"nav: robot holds {target}")
        _require(not any(f[0] == "at" and f[1] == target for f in state), f"nav: {target} already placed")
    else:
        _require(target in RECEPTACLES, f"{name}: {target} is not a receptacle")
        if name == "nav_to_receptacle":
            _require(("in", args[1], target) in state, f"{name}: {args[1]} is not in {target}")
        else:
            _require(_holds_no_target(state, target), f"{name}: {target} holds a target object")
    _require(target != here, f"{name}: robot is already at {target}")
    facts.discard(("robot_at", here, ROBOT))
    facts.add(("robot_at", target, ROBOT))
    return nav_cost(here, target)


def _pick(state: State, name: str, args: tuple[str, ...], facts: set, here: str) -> float:
    obj = args[0]
    receptacle = containing_receptacle(state, obj)
    _require(("not_holding", ROBOT) in state, "pick: hand is not empty")
    _require(receptacle is not None, f"pick: {obj} is in no receptacle")
    _require(here in (obj, receptacle), f"pick: robot is not at {obj}")
    _require(is_open(state, receptacle), f"pick: {receptacle} is closed")
    facts -= {("not_holding", ROBOT), ("in", obj, receptacle)}
    facts.add(("holding", obj, ROBOT))
    return STEP_COST


def _place(state: State, name: str, args: tuple[str, ...], facts: set, here: str) -> float:
    obj, goal = args[0], args[1]
    _require(("holding", obj, ROBOT) in state, f"place: robot does not hold {obj}")
    _require(goal in GOALS, f"place: {goal} is not a goal entity")
    _require(here == goal, f"place: robot is not at {goal}")
    facts.discard(("holding", obj, ROBOT))
    facts |= {("not_holding", ROBOT), ("at", obj, goal)}
    return STEP_COST


def _open_or_close(state: State, name: str, args: tuple[str, ...], facts: set, here: str) -> float:
    opening = name.startswith("open")
    receptacle = args[0]
    _require(receptacle in RECEPTACLES, f"{name}: unknown receptacle {receptacle!r}")
    _require(("fridge" in name) == is_fridge(receptacle), f"{name}: wrong receptacle type {receptacle}")
    _require(here == receptacle, f"{name}: robot is not at {receptacle}")
    if name.endswith("_by_name"):
        _require(_holds_no_target(state, receptacle), f"{name}: {receptacle} holds a target object")
    else:
        _require(("in", args[1], receptacle) in state, f"{name}: {args[1]} is not in {receptacle}")
    _require(is_open(state, receptacle) != opening, f"{name}: {receptacle} is already {'open' if opening else 'closed'}")
    facts.discard(closed_fact(receptacle) if opening else opened_fact(receptacle))
    facts.add(opened_fact(receptacle) if opening else closed_fact(receptacle))
    return STEP_COST


def apply_action(state: State, action: tuple[str, tuple[str, ...]]) -> tuple[State, float]:
    """Apply one Habitat-vocabulary action; return the next state and the step cost.

    Navigation costs :func:`nav_cost`; every other skill costs ``STEP_COST``.

    Raises:
        PlanningError: naming the unmet precondition.
    """
    name, args = action
    _require(name in ACTIONS, f"unknown action {name!r}")
    _require(len(args) >= 1 and args[-1] == ROBOT, f"{name}{args}: last argument must be {ROBOT}")
    effect = _navigate if name.startswith("nav") else {"pick": _pick, "place": _place}.get(name, _open_or_close)
    facts = set(state)
    cost = effect(state, name, args, facts, robot_location(state))
    return frozenset(facts), cost


def habitat_solution() -> tuple[tuple[str, tuple[str, ...]], ...]:
    """Habitat-Lab's 11-skill ``set_table`` solution, in PDDL names."""
    r = ROBOT
    return (
        ("nav_to_receptacle", ("cab_push_point_5", BOWL, r)),
        ("open_cab", ("cab_push_point_5", BOWL, r)),
        ("pick", (BOWL, r)),
        ("nav", (TARGETS[BOWL], r)),
        ("place", (BOWL, TARGETS[BOWL], r)),
        ("nav_to_receptacle", (FRIDGE, FRUIT, r)),
        ("open_fridge", (FRIDGE, FRUIT, r)),
        ("nav", (FRUIT, r)),
        ("pick", (FRUIT, r)),
        ("nav", (TARGETS[FRUIT], r)),
        ("place", (FRUIT, TARGETS[FRUIT], r)),
    )
