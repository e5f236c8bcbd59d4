"""The symbolic kitchen against Habitat-Lab's own set_table files (the installed habitat-lab wheel's YAML)."""

from __future__ import annotations

import pytest

from prefstudy.planning import habitat_files as hf
from prefstudy.planning.kitchen import (
    BOWL,
    CABS,
    FRIDGE,
    FRUIT,
    ROBOT,
    START,
    Episode,
    apply_action,
    closed_fact,
    containing_receptacle,
    habitat_solution,
    is_goal,
    opened_fact,
    pddl_name,
)


@pytest.fixture(scope="module")
def files() -> hf.HabitatFiles:
    return hf.read_habitat_files()


@pytest.fixture(scope="module")
def states(files) -> list:
    return hf.reachable_states(files)


def test_the_files_come_from_the_pinned_wheel(files, monkeypatch):
    import importlib.metadata

    assert importlib.metadata.version("habitat-lab") == hf.HABITAT_VERSION
    assert f"habitat-lab=={hf.HABITAT_VERSION}" in open("environment-nodeps.lock").read()
    assert (files.source / hf.DOMAIN_FILE).is_file() and (files.source / hf.PROBLEM_FILE).is_file()
    monkeypatch.setattr(hf, "HABITAT_VERSION", "0.0.1")  # another wheel than the one pinned: refused, in one line
    with pytest.raises(hf.HabitatFilesMissing, match=r"is installed; the kitchen is checked against 0.0.1's files"):
        hf.habitat_folder()
    assert set(files.actions) >= {"nav", "nav_to_receptacle", "pick", "place", "open_cab", "close_cab",
                                  "open_fridge", "close_fridge"}


def test_types_are_habitats(files):
    kitchen = hf.kitchen_parents()
    assert {child: kitchen[child] for child in files.parents} == files.parents


def test_predicates_are_habitats_with_the_named_departures(files):
    kitchen = hf.kitchen_predicates()
    parents = hf.kitchen_parents()

    def ancestor(kind: str, of: str) -> bool:
        while of != kind and of in parents:
            of = parents[of]
        return of == kind

    wider, narrower = set(), set()
    for name, types in files.predicates.items():
        ours = kitchen[hf.PREDICATE_NAMES.get(name, name)]
        assert len(ours) == len(types), name
        for habitat_type, our_type in zip(types, ours):
            if our_type != habitat_type:
                assert ancestor(our_type, habitat_type) or ancestor(habitat_type, our_type), (name, our_type)
                (wider if ancestor(our_type, habitat_type) else narrower).add(name)
    # "wider predicate types" and "object_at is at" name exactly these.
    assert wider == {"holding", "opened_cab", "closed_cab", "opened_fridge", "closed_fridge", "object_at"}
    assert narrower == {"object_at"}
    assert hf.PREDICATE_NAMES == {"object_at": "at"}
    assert set(kitchen) == {hf.PREDICATE_NAMES.get(p, p) for p in files.predicates}


def test_the_initial_state_is_habitats_plus_the_stated_simulator_facts(files):
    initial = Episode("habitat", ()).initial_state()
    habitat = {hf.kitchen_fact(a) for a in files.init}
    assert habitat == {closed_fact(FRIDGE), *(closed_fact(c) for c in CABS)}
    assert habitat <= initial
    assert initial - habitat == {("not_holding", ROBOT), ("robot_at", START, ROBOT),
                                 ("in", BOWL, "cab_push_point_5"), ("in", FRUIT, FRIDGE)}


def test_the_goal_is_habitats_on_every_reachable_state(files, states):
    assert {hf.kitchen_fact(a) for a in files.goal} == {
        ("at", BOWL, "target_bowl_target_0"), ("at", FRUIT, "target_fruit_target_1"), ("not_holding", ROBOT)}
    assert sum(map(is_goal, states)) > 0
    assert hf.goal_agrees(files, states)


def test_habitats_reference_solution_replays_to_the_goal(files):
    assert [(name, tuple(pddl_name(a) for a in args)) for name, args in files.solution] == list(habitat_solution())
    replayed = hf.replay_solution(files)
    assert len(replayed) == 12 and is_goal(replayed[-1]) and not any(map(is_goal, replayed[:-1]))


def test_every_disagreement_with_habitats_actions_is_a_named_departure(files, states):
    comparison = hf.compare_actions(files, states)
    assert comparison.states == len(states) > 1000
    assert comparison.unexplained == ()
    assert comparison.missing_effects == ()
    assert comparison.unexplained_deletions == ()
    behavioural = [d.name for d in hf.DEPARTURES if d.explains]
    assert {name: comparison.explained.get(name, 0) > 0 for name in behavioural} == dict.fromkeys(behavioural, True)
    assert comparison.agreed > 0.9 * comparison.tried
    table = hf.departures_table(comparison)
    assert list(table["departure"]) == [d.name for d in hf.DEPARTURES]


def _pick_ignoring_closed_drawers(state, action):
    """The kitchen broken as a careless edit would: pick from a closed drawer."""
    name, args = action
    receptacle = containing_receptacle(state, args[0]) if name == "pick" else None
    if receptacle not in CABS or opened_fact(receptacle) in state:
        return apply_action(state, action)
    after, cost = apply_action(state - {closed_fact(receptacle)} | {opened_fact(receptacle)}, action)
    return after - {opened_fact(receptacle)} | {closed_fact(receptacle)}, cost


def _place_keeping_the_hand_full(state, action):
    after, cost = apply_action(state, action)
    return (after - {("not_holding", ROBOT)}, cost) if action[0] == "place" else (after, cost)


def test_a_broken_kitchen_fails_the_comparison(files, states, monkeypatch):
    monkeypatch.setattr(hf, "apply_action", _pick_ignoring_closed_drawers)
    broken = hf.compare_actions(files, states, actions=("pick",))
    assert broken.unexplained and {a for a, _, habitat in broken.unexplained} == {"pick"}
    assert all(not habitat for _, _, habitat in broken.unexplained)  # the kitchen accepts what Habitat refuses

    monkeypatch.setattr(hf, "apply_action", _place_keeping_the_hand_full)
    broken = hf.compare_actions(files, states, actions=("place",))
    assert {f for _, _, f in broken.missing_effects} == {("not_holding", ROBOT)}


def test_a_missing_wheel_is_one_line_naming_the_fix(monkeypatch):
    def absent(name):
        raise hf.importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(hf.importlib.metadata, "distribution", absent)
    with pytest.raises(hf.HabitatFilesMissing, match=r"habitat-lab is not installed: run `make env`"):
        hf.read_habitat_files()
