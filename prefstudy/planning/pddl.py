"""PDDL text for the symbolic kitchen: the domain, PDDL3 problems and compiled problems.

The domain keeps Habitat-Lab's action names. Two helper parameters make action costs
static, as classical planners need: navigation names where the robot comes from
(``?from``; the cost depends on the distance), and ``pick`` names the receptacle the object
is taken from. :mod:`prefstudy.planning.trajectory` drops them to map plans back to Habitat's
vocabulary. Every entity is a domain constant; problems only state init and goal.

Monitors (added only to compiled domains that need them): ``operated`` records that a
receptacle was opened or closed; ``first_placed`` records which object was placed first
(``place`` splits into ``place_first`` and ``place``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .kitchen import (
    CABS,
    FRIDGE,
    GOALS,
    LOCATIONS,
    OBJECTS,
    ROBOT,
    START,
    TARGETS,
    Episode,
    nav_cost,
)

TYPES = """(:types static_obj_type robot_entity_type - object
          art_receptacle_entity_type obj_type - static_obj_type
          cab_type fridge_type - art_receptacle_entity_type
          movable_entity_type goal_entity_type - obj_type)"""

PREDICATES = """(:predicates
    (in ?obj - obj_type ?recep - art_receptacle_entity_type)
    (holding ?obj - obj_type ?robot - robot_entity_type)
    (not_holding ?robot - robot_entity_type)
    (opened_cab ?r - art_receptacle_entity_type)
    (closed_cab ?r - art_receptacle_entity_type)
    (opened_fridge ?r - art_receptacle_entity_type)
    (closed_fridge ?r - art_receptacle_entity_type)
    (robot_at ?e - static_obj_type ?robot - robot_entity_type)
    (at ?obj - obj_type ?goal - goal_entity_type)"""


@dataclass(frozen=True)
class SoftGoal:
    """A soft goal of a compiled problem: ``literal`` should hold at the end, else pay ``weight``.

    Attributes:
        name: identifier (PDDL-safe).
        literal: the PDDL literal wanted at the end.
        complement: its negation, as a PDDL literal.
        weight: integer cost of forgoing it.
        pddl3: the PDDL3 constraint body the soft goal stands for.
        monitor: monitor predicate the literal needs (or ``None``).
    """

    name: str
    literal: str
    complement: str
    weight: int
    pddl3: str
    monitor: str | None = None


def _constants() -> str:
    cabs = " ".join(CABS)
    return (
        "(:constants\n"
        f"    {ROBOT} - robot_entity_type\n    {START} - static_obj_type\n"
        f"    {FRIDGE} - fridge_type\n    {cabs} - cab_type\n"
        f"    {' '.join(OBJECTS)} - movable_entity_type\n    {' '.join(GOALS)} - goal_entity_type)"
    )


def _action(name: str, params: str, pre: list[str], eff: list[str], cost: str) -> str:
    pre_s = "\n        ".join(pre)
    eff_s = "\n        ".join([*eff, f"(increase (total-cost) {cost})"])
    return (
        f"  (:action {name}\n    :parameters ({params})\n"
        f"    :precondition (and\n        {pre_s})\n    :effect (and\n        {eff_s}))"
    )


def _skill_actions(step_cost: int, monitors: frozenset[str], mode: list[str]) -> list[str]:
    rob = "?robot - robot_entity_type"
    move = ["(not (robot_at ?from ?robot))"]
    nav_cost_term = "(nav-cost ?from ?to)"
    empty = "(forall (?o - obj_type) (not (in ?o ?to)))"
    acts = [
        _action(
            "nav", f"?from - static_obj_type ?to - obj_type {rob}",
            [*mode, "(robot_at ?from ?robot)", "(not (holding ?to ?robot))",
             "(forall (?g - goal_entity_type) (not (at ?to ?g)))"],
            [*move, "(robot_at ?to ?robot)"], nav_cost_term),
        _action(
            "nav_to_receptacle",
            f"?from - static_obj_type ?to - art_receptacle_entity_type ?obj - obj_type {rob}",
            [*mode, "(robot_at ?from ?robot)", "(in ?obj ?to)"],
            [*move, "(robot_at ?to ?robot)"], nav_cost_term),
        _action(
            "nav_to_receptacle_by_name", f"?from - static_obj_type ?to - art_receptacle_entity_type {rob}",
            [*mode, "(robot_at ?from ?robot)", empty],
            [*move, "(robot_at ?to ?robot)"], nav_cost_term),
    ]
    pick_pre = [*mode, "(not_holding ?robot)", "(in ?obj ?recep)",
                "(or (robot_at ?obj ?robot) (robot_at ?recep ?robot))",
                "(or (opened_cab ?recep) (opened_fridge ?recep))"]
    acts.append(_action(
        "pick", f"?obj - movable_entity_type ?recep - art_receptacle_entity_type {rob}", pick_pre,
        ["(holding ?obj ?robot)", "(not (not_holding ?robot))", "(not (in ?obj ?recep))"], str(step_cost)))
    place_pre = [*mode, "(holding ?obj ?robot)", "(robot_at ?goal ?robot)"]
    place_eff = ["(not (holding ?obj ?robot))", "(not_holding ?robot)", "(at ?obj ?goal)"]
    place_params = f"?obj - movable_entity_type ?goal - goal_entity_type {rob}"
    if "first_placed" in monitors:
        acts.append(_action("place_first", place_params, [*place_pre, "(nothing_placed)"],
                            [*place_eff, "(not (nothing_placed))", "(first_placed ?obj)"], str(step_cost)))
        place_pre = [*place_pre, "(not (nothing_placed))"]
    acts.append(_action("place", place_params, place_pre, place_eff, str(step_cost)))
    for kind, rtype in (("cab", "cab_type"), ("fridge", "fridge_type")):
        for verb, before, after in (("open", "closed", "opened"), ("close", "opened", "closed")):
            eff = [f"(not ({before}_{kind} ?r))", f"({after}_{kind} ?r)"]
            if "operated" in monitors:
                eff.append("(operated ?r)")
            at = ["(robot_at ?r ?robot)", f"({before}_{kind} ?r)"]
            acts.append(_action(f"{verb}_{kind}", f"?r - {rtype} ?obj - obj_type {rob}",
                                [*mode, *at, "(in ?obj ?r)"], eff, str(step_cost)))
            acts.append(_action(f"{verb}_{kind}_by_name", f"?r - {rtype} {rob}",
                                [*mode, *at, "(forall (?o - obj_type) (not (in ?o ?r)))"], eff, str(step_cost)))
    return acts


def _end_phase_actions(soft_goals: tuple[SoftGoal, ...]) -> list[str]:
    """Keyder & Geffner's compilation of soft goals: after ``end_phase`` each soft goal is
    collected (it holds, free) or forgone (it does not, pay its weight), in a fixed order so
    that each plan has one completion."""
    acts = [_action("end_phase", "", ["(normal_mode)"], ["(not (normal_mode))", "(end_mode)"], "0")]
    for i, goal in enumerate(soft_goals):
        ready = ["(end_mode)"] + ([f"(done_{i - 1})"] if i else [])
        acts.append(_action(f"collect_{goal.name}", "", [*ready, goal.literal], [f"(done_{i})"], "0"))
        acts.append(_action(f"forgo_{goal.name}", "", [*ready, goal.complement], [f"(done_{i})"], str(goal.weight)))
    return acts


def domain_pddl(
    step_cost: int,
    soft_goals: tuple[SoftGoal, ...] = (),
    *,
    pddl3: bool = False,
    name: str = "set_table",
) -> str:
    """The domain: classical with action costs, or the PDDL3 form an OPTIC user would run.

    Args:
        step_cost: integer cost of every non-navigation skill.
        soft_goals: compile these into the domain (classical form only).
        pddl3: declare the PDDL3 requirements (the preferences live in the problem).
    """
    monitors = frozenset(g.monitor for g in soft_goals if g.monitor)
    mode = ["(normal_mode)"] if soft_goals else []
    requirements = ":typing :negative-preconditions :disjunctive-preconditions :universal-preconditions :action-costs"
    if pddl3:
        requirements += " :constraints :preferences"
    extra_preds = []
    if "operated" in monitors:
        extra_preds.append("(operated ?r - art_receptacle_entity_type)")
    if "first_placed" in monitors:
        extra_preds += ["(nothing_placed)", "(first_placed ?obj - obj_type)"]
    if soft_goals:
        extra_preds += ["(normal_mode)", "(end_mode)"] + [f"(done_{i})" for i in range(len(soft_goals))]
    predicates = PREDICATES + "".join(f"\n    {p}" for p in extra_preds) + ")"
    actions = _skill_actions(step_cost, monitors, mode) + _end_phase_actions(soft_goals) * bool(soft_goals)
    return (
        f"(define (domain {name})\n  (:requirements {requirements})\n  {TYPES}\n  {_constants()}\n"
        f"  {predicates}\n  (:functions (total-cost) - number\n"
        "    (nav-cost ?from - static_obj_type ?to - static_obj_type) - number)\n"
        + "\n".join(actions)
        + ")\n"
    )


def _init_facts(episode: Episode, cost_scale: int, cost_multiplier: int = 1) -> list[str]:
    facts = ["(" + " ".join(f) + ")" for f in sorted(episode.initial_state())]
    facts.append("(= (total-cost) 0)")
    for a in LOCATIONS:
        for b in LOCATIONS:
            # every pair, even a == b: an undefined numeric value makes validators refuse the problem
            facts.append(f"(= (nav-cost {a} {b}) {cost_multiplier * math.ceil(cost_scale * nav_cost(a, b))})")
    return facts


def _goal_facts() -> list[str]:
    return [f"(at {obj} {TARGETS[obj]})" for obj in OBJECTS] + [f"(not_holding {ROBOT})"]


def problem_pddl(episode: Episode, cost_scale: int, soft_goals: tuple[SoftGoal, ...] = (), *, name: str | None = None,
                 cost_multiplier: int = 1) -> str:
    """The classical problem (with soft goals compiled, if any); navigation costs are
    multiplied by ``cost_multiplier`` (the expected-cost problems of :mod:`prefstudy.evaluation.closed_loop`)."""
    init = _init_facts(episode, cost_scale, cost_multiplier)
    goal = _goal_facts()
    if soft_goals:
        init.append("(normal_mode)")
        goal.append(f"(done_{len(soft_goals) - 1})")
    if any(g.monitor == "first_placed" for g in soft_goals):
        init.append("(nothing_placed)")
    return _problem_text(name or episode.name, init, goal, "(:metric minimize (total-cost))")


def pddl3_problem(episode: Episode, cost_scale: int, soft_goals: tuple[SoftGoal, ...], *, name: str | None = None) -> str:
    """The PDDL3 problem: the user's preference as ``(:constraints (preference ...))``."""
    body = "\n    ".join(f"(preference {g.name} {g.pddl3})" for g in soft_goals)
    constraints = f"  (:constraints (and\n    {body}))\n" if soft_goals else ""
    violations = " ".join(f"(* {g.weight} (is-violated {g.name}))" for g in soft_goals)
    metric = f"(:metric minimize (+ (total-cost) {violations}))" if soft_goals else "(:metric minimize (total-cost))"
    return _problem_text(name or episode.name, _init_facts(episode, cost_scale), _goal_facts(), metric, constraints)


def _problem_text(name: str, init: list[str], goal: list[str], metric: str, constraints: str = "") -> str:
    init_s = "\n    ".join(init)
    goal_s = "\n    ".join(goal)
    return (
        f"(define (problem {name})\n  (:domain set_table)\n  (:init\n    {init_s})\n"
        f"  (:goal (and\n    {goal_s}))\n{constraints}  {metric})\n"
    )
