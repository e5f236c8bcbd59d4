"""The symbolic kitchen checked against Habitat-Lab's own ``set_table`` files.

Habitat-Lab's wheel (installed ``--no-deps``: its Python package needs habitat-sim, its YAML does
not) ships the rearrange PDDL domain (``replica_cad.yaml``) and the ``set_table`` problem. This
module reads both with PyYAML and compares them with :mod:`prefstudy.planning.kitchen` by
behaviour, not by text: every grounding of every Habitat action is tried in every state the
kitchen can reach from Habitat's initial state, Habitat's precondition is evaluated on the
kitchen's facts, and every disagreement must be explained by one of :data:`DEPARTURES`, the
kitchen's deliberate departures from Habitat's files. A departure that explains nothing is stale.
"""

from __future__ import annotations

import importlib.metadata
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import yaml

from ..core.errors import PlanningError, PrefstudyError
from .kitchen import (
    FRIDGE,
    ROBOT,
    Episode,
    Fact,
    State,
    apply_action,
    containing_receptacle,
    is_goal,
    is_open,
    opened_fact,
    pddl_name,
    robot_location,
)
from .pddl import PREDICATES, TYPES

HABITAT_VERSION = "0.3.320260507"
DOMAIN_FILE = "habitat/tasks/rearrange/multi_task/domain_configs/replica_cad.yaml"
PROBLEM_FILE = "habitat/config/habitat/task/rearrange/pddl/set_table.yaml"
# The kitchen's predicate for each of Habitat's, where the name differs.
PREDICATE_NAMES = {"object_at": "at"}

Atom = tuple[str, tuple[str, ...]]


class HabitatFilesMissing(PrefstudyError):
    """Habitat-Lab's wheel is not installed."""


@dataclass(frozen=True)
class HabitatAction:
    """One action of Habitat's domain: typed parameters, precondition expression, added facts."""

    name: str
    parameters: tuple[tuple[str, str], ...]
    precondition: object
    postcondition: tuple[Atom, ...]


@dataclass(frozen=True)
class HabitatFiles:
    """What the kitchen is checked against, read from the wheel.

    Attributes:
        parents: type -> its parent type.
        entities: entity name -> type, Habitat's spelling (constants and problem objects).
        predicates: predicate -> parameter types.
        actions: name -> action.
        init, goal: the problem's facts (goal: a conjunction of atoms).
        solution: the reference plan.
        source: the folder the files were read from.
    """

    parents: dict[str, str]
    entities: dict[str, str]
    predicates: dict[str, tuple[str, ...]]
    actions: dict[str, HabitatAction]
    init: tuple[Atom, ...]
    goal: tuple[Atom, ...]
    solution: tuple[Atom, ...]
    source: Path


def parse_atom(text: str) -> Atom:
    """``"robot_at(obj, robot)"`` -> ``("robot_at", ("obj", "robot"))``."""
    match = re.fullmatch(r"\s*(\w+)\((.*)\)\s*", text)
    if match is None:
        raise PrefstudyError(f"Habitat file: {text!r} is not an atom name(arg, ...)")
    return match[1], tuple(a.strip() for a in match[2].split(",") if a.strip())


def habitat_folder() -> Path:
    """The installed wheel's root (where ``habitat/`` lies)."""
    try:
        distribution = importlib.metadata.distribution("habitat-lab")
    except importlib.metadata.PackageNotFoundError:
        raise HabitatFilesMissing(
            f"habitat-lab is not installed: run `make env` (it installs habitat-lab=={HABITAT_VERSION} --no-deps)"
        ) from None
    if distribution.version != HABITAT_VERSION:
        raise HabitatFilesMissing(f"habitat-lab {distribution.version} is installed; the kitchen is checked against "
                                  f"{HABITAT_VERSION}'s files: run `make env` (environment-nodeps.lock pins it)")
    return Path(str(distribution.locate_file("")))


def read_habitat_files(folder: Path | None = None) -> HabitatFiles:
    """Read Habitat's domain and ``set_table`` problem (from the installed wheel by default)."""
    root = folder or habitat_folder()
    domain = yaml.safe_load((root / DOMAIN_FILE).read_text())
    problem = yaml.safe_load((root / PROBLEM_FILE).read_text())
    parents = {child: parent for parent, children in domain["types"].items() for child in children}
    entities = {c["name"]: c["expr_type"] for c in domain["constants"]}
    entities |= {o["name"]: o["expr_type"] for o in problem["objects"]}
    predicates = {p["name"]: tuple(a["expr_type"] for a in p["args"]) for p in domain["predicates"]}
    actions = {
        a["name"]: HabitatAction(
            a["name"],
            tuple((p["name"], p["expr_type"]) for p in a["parameters"]),
            a["precondition"],
            tuple(parse_atom(t) for t in a["postcondition"]),
        )
        for a in domain["actions"]
    }
    goal = problem["goal"]
    if goal["expr_type"] != "AND" or not all(isinstance(g, str) for g in goal["sub_exprs"]):
        raise PrefstudyError(f"{root / PROBLEM_FILE}: goal: expected a conjunction of atoms")
    return HabitatFiles(
        parents, entities, predicates, actions,
        tuple(parse_atom(t) for t in problem["init"]),
        tuple(parse_atom(t) for t in goal["sub_exprs"]),
        tuple(parse_atom(t) for t in problem["solution"]),
        root,
    )


def is_subtype(files: HabitatFiles, kind: str, ancestor: str) -> bool:
    while kind != ancestor and kind in files.parents:
        kind = files.parents[kind]
    return kind == ancestor


def kitchen_fact(atom: Atom) -> Fact:
    """A Habitat atom over entities, as the kitchen's fact."""
    name, args = atom
    return (PREDICATE_NAMES.get(name, name), *(pddl_name(a) for a in args))


Condition = Callable[[State, dict[str, str]], bool]


def compile_condition(files: HabitatFiles, expression: object) -> Condition:
    """Habitat's precondition ``expression`` as a test on the kitchen's facts: ``f(state,
    binding)`` with ``binding`` mapping the action's parameter names to kitchen entity names.
    Atoms are parsed, and quantifiers grounded, once."""
    if expression is None:
        return lambda state, binding: True
    if isinstance(expression, str):
        name, args = parse_atom(expression)
        predicate, fixed = PREDICATE_NAMES.get(name, name), {a: pddl_name(a) for a in args}
        return lambda state, binding: (predicate, *(binding.get(a) or fixed[a] for a in args)) in state
    assert isinstance(expression, dict)
    if "quantifier" in expression:
        inputs = tuple((i["name"], i["expr_type"]) for i in expression["inputs"])
        names = [n for n, _ in inputs]
        grounds = [dict(zip(names, map(pddl_name, g))) for g in groundings(files, inputs)]
        inner = compile_condition(files, {k: v for k, v in expression.items() if k not in ("quantifier", "inputs")})
        combine = all if expression["quantifier"] == "FORALL" else any
        return lambda state, binding: combine(inner(state, binding | g) for g in grounds)
    parts = [compile_condition(files, e) for e in expression["sub_exprs"]]
    kind = expression["expr_type"]
    if kind == "AND":
        return lambda state, binding: all(p(state, binding) for p in parts)
    if kind == "OR":
        return lambda state, binding: any(p(state, binding) for p in parts)
    if kind == "NAND":
        return lambda state, binding: not all(p(state, binding) for p in parts)
    if kind == "NOT":
        return lambda state, binding: not parts[0](state, binding)
    raise PrefstudyError(f"Habitat file: unknown expr_type {kind!r}")


def groundings(files: HabitatFiles, parameters: tuple[tuple[str, str], ...]) -> list[tuple[str, ...]]:
    """Every tuple of entities whose types fit ``parameters``, in the file's order."""
    result: list[tuple[str, ...]] = [()]
    for _, kind in parameters:
        fitting = [e for e, t in files.entities.items() if is_subtype(files, t, kind)]
        result = [g + (e,) for g in result for e in fitting]
    return result


@dataclass(frozen=True)
class Departure:
    """A deliberate difference between the kitchen and Habitat's files.

    Attributes:
        name: short identifier.
        habitat: what Habitat's file says.
        kitchen: what the kitchen does.
        why: the reason.
        explains: (state, action, arguments in kitchen names, Habitat accepts) -> whether this
            departure accounts for the two disagreeing there; ``None`` for a departure in the
            text of the domain rather than in which actions apply.
    """

    name: str
    habitat: str
    kitchen: str
    why: str
    explains: Callable[[State, str, tuple[str, ...], bool], bool] | None = None


def _placed(state: State, obj: str) -> bool:
    return any(f[0] == "at" and f[1] == obj for f in state)


def _holds_target(state: State, receptacle: str) -> bool:
    return any(f[0] == "in" and f[2] == receptacle for f in state)


DEPARTURES: tuple[Departure, ...] = (
    Departure(
        "object_at is at", "object_at(obj, at_entity)", "at(obj, goal)",
        "objects are only ever placed on goal entities; the shorter name reads better in plans"),
    Departure(
        "wider predicate types", "holding(movable_entity_type, …), opened_cab(cab_type), …",
        "holding(obj_type, …), opened_cab(art_receptacle_entity_type), …",
        "the actions only produce well-typed facts, so the wider types admit nothing more"),
    Departure(
        "stated simulator facts", "init lists only the closed fridge and drawers",
        "init also states not_holding(robot_0), robot_at(robot_start, robot_0) and in(obj, receptacle)",
        "Habitat reads these from the scene; the kitchen has no scene"),
    Departure(
        "effects delete", "postconditions only add facts (the simulator makes the old ones false)",
        "each effect also deletes the facts it contradicts (the old robot_at, not_holding, closed_*, in)",
        "a symbolic state has no simulator to make them false"),
    Departure(
        "no move in place", "nav(x) applies when the robot is at x", "a move to where the robot is is refused",
        "a zero-effect step would pad trajectories that users compare",
        lambda s, a, args, habitat: habitat and a.startswith("nav") and robot_location(s) == args[0]),
    Departure(
        "no nav to a held or placed object", "nav(obj) has no precondition",
        "nav to an object the robot holds or has placed is refused",
        "the robot is already with a held object, and a placed one is at its target entity",
        lambda s, a, args, habitat: habitat and a == "nav"
        and (("holding", args[0], ROBOT) in s or _placed(s, args[0]))),
    Departure(
        "by-name skills only where no target lies", "*_by_name(receptacle) applies to any receptacle",
        "*_by_name applies only to a receptacle that holds no target object",
        "for a receptacle with a target the object-naming skill is the same motion; one name per motion",
        lambda s, a, args, habitat: habitat and a.endswith("_by_name") and _holds_target(s, args[0])),
    Departure(
        "pick needs an empty hand", "pick has no hand precondition", "pick needs not_holding(robot_0)",
        "the robot has one gripper",
        lambda s, a, args, habitat: habitat and a == "pick" and ("not_holding", ROBOT) not in s),
    Departure(
        "pick only from a receptacle", "pick(obj) applies wherever the robot is at obj",
        "pick needs the object in a receptacle: a placed object stays placed",
        "the task ends with both objects on the table; picking one up again is never part of setting it",
        lambda s, a, args, habitat: habitat and a == "pick" and containing_receptacle(s, args[0]) is None),
    Departure(
        "pick needs an open fridge", "pick checks closed drawers only (physics blocks the closed fridge)",
        "pick needs the fridge open too", "without physics, the closed fridge must block the pick symbolically",
        lambda s, a, args, habitat: habitat and a == "pick" and containing_receptacle(s, args[0]) == FRIDGE
        and opened_fact(FRIDGE) not in s),
    Departure(
        "pick from the receptacle's marker", "pick needs robot_at(obj): within 2.0 m of the object",
        "pick also applies at the marker of the receptacle holding the object",
        "the object inside a drawer or fridge is within 2.0 m of its marker, so Habitat's robot_at holds there",
        lambda s, a, args, habitat: not habitat and a == "pick"
        and robot_location(s) == containing_receptacle(s, args[0]) and is_open(s, robot_location(s))),
)

# Pairs of kitchen facts that cannot both hold: an effect that adds one deletes the other.
def _contradicts(added: Fact, removed: Fact) -> bool:
    if added[0] == "robot_at":
        return removed[0] == "robot_at"
    if added[0] == "holding":
        return removed == ("not_holding", ROBOT) or (removed[0] == "in" and removed[1] == added[1])
    if added[0] == "not_holding":
        return removed[0] == "holding"
    for kind in ("cab", "fridge"):
        if added[0] in (f"opened_{kind}", f"closed_{kind}"):
            return removed[0] in (f"opened_{kind}", f"closed_{kind}") and removed[1] == added[1]
    return False


@dataclass(frozen=True)
class HabitatComparison:
    """The behavioural comparison of the kitchen with Habitat's domain.

    Attributes:
        states: kitchen states compared.
        tried: (state, grounded action) pairs compared.
        agreed: pairs where both accept or both refuse.
        explained: departure name -> disagreements it explains.
        unexplained: disagreements no departure explains: (action, arguments, Habitat accepts).
        missing_effects: transitions where a Habitat postcondition does not hold after the kitchen's step.
        unexplained_deletions: facts the kitchen deletes that no added fact contradicts.
    """

    states: int
    tried: int
    agreed: int
    explained: dict[str, int]
    unexplained: tuple[tuple[str, tuple[str, ...], bool], ...]
    missing_effects: tuple[tuple[str, tuple[str, ...], Fact], ...]
    unexplained_deletions: tuple[tuple[str, tuple[str, ...], Fact], ...]


def _kitchen_step(state: State, name: str, args: tuple[str, ...]) -> State | None:
    try:
        return apply_action(state, (name, args))[0]
    except PlanningError:
        return None


def reachable_states(files: HabitatFiles, episode: Episode | None = None) -> list[State]:
    """Every kitchen state reachable from ``episode`` (Habitat's own, everything closed, by default)
    by groundings of Habitat's actions, in a deterministic order."""
    start = (episode or Episode("habitat", ())).initial_state()
    grounded = [(a.name, tuple(pddl_name(x) for x in g)) for a in files.actions.values() for g in groundings(files, a.parameters)]
    order, seen, frontier = [start], {start}, [start]
    while frontier:
        state = frontier.pop()
        for name, args in grounded:
            after = _kitchen_step(state, name, args)
            if after is not None and after not in seen:
                seen.add(after)
                order.append(after)
                frontier.append(after)
    return order


def compare_actions(files: HabitatFiles, states: list[State], actions: tuple[str, ...] | None = None) -> HabitatComparison:
    """Try every grounding of Habitat's ``actions`` (all by default) in every one of ``states``:
    Habitat's precondition on the kitchen's facts against whether the kitchen applies it, and
    Habitat's postconditions against the kitchen's next state."""
    tried = agreed = 0
    explained: Counter[str] = Counter()
    unexplained, missing, deletions = [], [], []
    chosen = [a for a in files.actions.values() if actions is None or a.name in actions]
    grounded = []
    for action in chosen:
        condition = compile_condition(files, action.precondition)
        for args in groundings(files, action.parameters):
            kitchen_args = tuple(pddl_name(a) for a in args)
            binding = dict(zip([n for n, _ in action.parameters], kitchen_args))
            added = [kitchen_fact((n, tuple(dict(zip([p for p, _ in action.parameters], args)).get(a, a) for a in a_args)))
                     for n, a_args in action.postcondition]
            grounded.append((action, kitchen_args, binding, condition, added))
    for state in states:
        for action, kitchen_args, binding, condition, added in grounded:
            habitat = condition(state, binding)
            after = _kitchen_step(state, action.name, kitchen_args)
            tried += 1
            if habitat == (after is not None):
                agreed += 1
            else:
                reasons = [d.name for d in DEPARTURES if d.explains and d.explains(state, action.name, kitchen_args, habitat)]
                explained.update(reasons)
                if not reasons:
                    unexplained.append((action.name, kitchen_args, habitat))
            if after is None:
                continue
            if habitat:
                missing += [(action.name, kitchen_args, f) for f in added if f not in after]
            deletions += [(action.name, kitchen_args, f) for f in sorted(state - after)
                          if not any(_contradicts(a, f) for a in added)]
    return HabitatComparison(len(states), tried, agreed, dict(explained), tuple(unexplained), tuple(missing), tuple(deletions))


def departures_table(comparison: HabitatComparison) -> pd.DataFrame:
    """One row per departure: what Habitat's file says, what the kitchen does, why, and how many of
    the compared (state, grounding) pairs it accounts for ("in the text" for a departure in the domain's text)."""
    return pd.DataFrame([
        {"departure": d.name, "Habitat's file": d.habitat, "the kitchen": d.kitchen, "why": d.why,
         "disagreements": f"{comparison.explained.get(d.name, 0):,}" if d.explains else "in the text"}
        for d in DEPARTURES
    ])


def kitchen_predicates() -> dict[str, tuple[str, ...]]:
    """The kitchen's PDDL predicates and their parameter types."""
    return {m[1]: tuple(re.findall(r"- (\w+)", m[2])) for m in re.finditer(r"\((\w+)((?: \?\w+ - \w+)+)\)", PREDICATES)}


def kitchen_parents() -> dict[str, str]:
    """The kitchen's PDDL type -> parent type."""
    parents = {}
    for children, parent in re.findall(r"((?:\w+ )+)- (\w+)", TYPES.replace("(:types", "")):
        parents |= {child: parent for child in children.split()}
    return parents


def goal_agrees(files: HabitatFiles, states: list[State]) -> bool:
    """Whether Habitat's goal and the kitchen's :func:`is_goal` agree on every state."""
    return all(is_goal(s) == all(kitchen_fact(a) in s for a in files.goal) for s in states)


def replay_solution(files: HabitatFiles, episode: Episode | None = None) -> list[State]:
    """Habitat's reference solution stepped through the kitchen: the states after each step."""
    state = (episode or Episode("habitat", ())).initial_state()
    states = [state]
    for name, args in files.solution:
        state, _ = apply_action(state, (name, tuple(pddl_name(a) for a in args)))
        states.append(state)
    return states



def habitat_check_table(files: HabitatFiles, states: list[State], comparison: HabitatComparison) -> pd.DataFrame:
    """What was checked against Habitat's files, and what it found (one row per check)."""
    initial = Episode("habitat", ()).initial_state()
    init = {kitchen_fact(a) for a in files.init}
    ours = kitchen_predicates()
    replayed = replay_solution(files)
    rows = [
        ("types", f"{len(files.parents)} parent links",
         "same" if all(kitchen_parents().get(c) == p for c, p in files.parents.items()) else "differ"),
        ("predicates", f"{len(files.predicates)}",
         f"{sum(PREDICATE_NAMES.get(p, p) in ours for p in files.predicates)} modelled, {len(PREDICATE_NAMES)} renamed"),
        ("initial state", f"{len(init)} facts",
         f"{'all' if init <= initial else 'not all'} hold in ep00, which states {len(initial - init)} more"),
        ("goal", f"{len(files.goal)} facts", f"agrees with the kitchen's goal on {len(states):,} reachable states"
         if goal_agrees(files, states) else "disagrees"),
        ("reference solution", f"{len(files.solution)} skills",
         "replays to the goal" if is_goal(replayed[-1]) else "does not reach the goal"),
        ("actions", f"{len(files.actions)} actions, {comparison.tried:,} (state, grounding) pairs",
         f"{comparison.agreed:,} agree, {comparison.tried - comparison.agreed - len(comparison.unexplained):,} "
         f"differ by a named departure, {len(comparison.unexplained)} unexplained"),
        ("effects", "postconditions of the applicable pairs",
         f"{len(comparison.missing_effects)} missing, {len(comparison.unexplained_deletions)} unexplained deletions"),
    ]
    return pd.DataFrame(rows, columns=["check", "Habitat's file", "the kitchen"])
