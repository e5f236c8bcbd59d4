import numpy as np
import pytest

from prefstudy.core.config import load_config
from prefstudy.core.errors import ArtifactError, ConfigError
from prefstudy.data.dataset import (
    SPLITS,
    build_dataset,
    episode_pairs,
    example_queries,
    load_split,
    split_preferences,
)
from prefstudy.data.targets import answer_codes, consistent_set_sizes
from prefstudy.data.users import NONE, A, B, ChoiceModel, choice_probabilities, noise_free_choices, sample_choices
from prefstudy.planning.features import trajectory_features
from prefstudy.planning.kitchen import BOWL, CABS, FRIDGE, FRUIT, ROBOT, TARGETS, Episode
from prefstudy.planning.preferences import cost_matrix, preference_space
from prefstudy.planning.trajectory import replay
from tests.conftest import ROOT

R = ROBOT


def fridge_first_leave_open():
    """Fruit first, both receptacles left open: operated 2 of 5."""
    return (
        ("nav_to_receptacle", (FRIDGE, FRUIT, R)), ("open_fridge", (FRIDGE, FRUIT, R)), ("pick", (FRUIT, R)),
        ("nav", (TARGETS[FRUIT], R)), ("place", (FRUIT, TARGETS[FRUIT], R)),
        ("nav_to_receptacle", (CABS[1], BOWL, R)), ("open_cab", (CABS[1], BOWL, R)), ("pick", (BOWL, R)),
        ("nav", (TARGETS[BOWL], R)), ("place", (BOWL, TARGETS[BOWL], R)),
    )


def test_costs_of_hand_made_trajectories():
    space = preference_space(load_config(ROOT / "configs/default.yaml"))
    episode = Episode("e", (CABS[3],))  # cab_push_point_7 starts open and is never touched
    trajectory = replay(episode, fridge_first_leave_open())
    features = trajectory_features(trajectory)
    # 3 of 5 open at the end: (3 - 2) / 5; 2 operated: 2*2/5 - 1; fruit first: +1
    assert features == pytest.approx({"receptacles_open": 0.2, "receptacles_operated": -0.2, "fruit_before_bowl": 1.0})
    costs = cost_matrix(np.array([[0.2, -0.2, 1.0]]), space)[0]
    label = {space.label(p): c for p, c in enumerate(costs)}
    assert label["closed/fewer/bowl_first"] == pytest.approx(0.2 - 0.2 + 1.0)
    assert label["open/more/fruit_first"] == pytest.approx(-0.2 + 0.2 - 1.0)
    assert label["no_preference/no_preference/no_preference"] == 0.0
    assert np.all(np.abs(cost_matrix(np.array([[1.0, 1.0, 1.0]]), space)) <= 3)


def test_choice_model_limits():
    diff = np.linspace(-2, 2, 41)
    zeros = np.zeros_like(diff)
    for beta in (0.5, 1.0, 10.0):
        for tau in (0.0, 0.1):
            p = choice_probabilities(zeros, diff, beta, tau)
            assert np.allclose(p.sum(axis=-1), 1) and (p >= 0).all()
            # symmetry: swapping a and b swaps P(a) and P(b)
            q = choice_probabilities(diff, zeros, beta, tau)
            assert np.allclose(p[:, 0], q[:, 1]) and np.allclose(p[:, 2], q[:, 2])
    # tau = 0: two-option Boltzmann, P(a) = exp(-b*ca) / (exp(-b*ca) + exp(-b*cb))
    ca, cb, beta = 0.3, -0.5, 1.7
    p = choice_probabilities(np.array(ca), np.array(cb), beta, 0.0)
    assert p[0] == pytest.approx(np.exp(-beta * ca) / (np.exp(-beta * ca) + np.exp(-beta * cb)))
    assert p[2] == pytest.approx(0.0)
    # beta -> infinity: the noise-free choice
    far = choice_probabilities(zeros, diff, 1e6, 0.1)
    clean = choice_probabilities(zeros, diff, None, 0.1)
    assert np.allclose(far[np.abs(np.abs(diff) - 0.1) > 1e-9], clean[np.abs(np.abs(diff) - 0.1) > 1e-9])
    assert list(noise_free_choices(np.zeros(3), np.array([1.0, -1.0, 0.05]), 0.1)) == [A, B, NONE]


def test_sampled_choices_follow_the_model():
    rng = np.random.default_rng(0)
    cost_b = np.full(200_000, 0.4)
    draws = sample_choices(np.zeros_like(cost_b), cost_b, 1.0, 0.1, rng)
    expected = choice_probabilities(np.array(0.0), np.array(0.4), 1.0, 0.1)
    assert np.allclose(np.bincount(draws, minlength=3) / len(draws), expected, atol=0.005)


def _toy_costs(n_traj, n_pref, seed=0):
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(-1, 1, size=(n_traj, n_pref)) * 5) / 5


def test_splits_are_disjoint_and_deterministic(tmp_path, write_config):
    config = load_config(write_config("dataset:\n  examples: 3000\n", "ds"))
    space = preference_space(config)
    episode_index = np.repeat(np.arange(3), 12)
    costs = _toy_costs(len(episode_index), space.size)
    build_dataset(tmp_path / "a", episode_index, costs, space, config, ChoiceModel(config.users.tau))
    build_dataset(tmp_path / "b", episode_index, costs, space, config, ChoiceModel(config.users.tau))
    for name in SPLITS:
        assert (tmp_path / "a" / f"{name}.npz").read_bytes() == (tmp_path / "b" / f"{name}.npz").read_bytes()
    splits = {name: load_split(tmp_path / "a", name) for name in SPLITS}
    pairs = {name: {tuple(sorted(q)) for q in s.queries.reshape(-1, 2).tolist()} for name, s in splits.items()}
    prefs = {name: set(s.preferences.tolist()) for name, s in splits.items()}
    for x, y in (("train", "val"), ("train", "test"), ("val", "test")):
        assert not pairs[x] & pairs[y]
        assert not prefs[x] & prefs[y]
    assert set().union(*prefs.values()) == set(range(space.size))
    assert sum(len(s) for s in splits.values()) == pytest.approx(3000, rel=0.01)
    for s in splits.values():
        q = s.queries
        assert (episode_index[q[..., 0]] == episode_index[q[..., 1]]).all() and (q[..., 0] != q[..., 1]).all()
        # every preference of the split answers every sequence
        assert len(s) == len(s.queries) * len(s.preferences)
        clean = noise_free_choices(costs[s.example_queries()[..., 0], s.example_preference[:, None]],
                                   costs[s.example_queries()[..., 1], s.example_preference[:, None]], config.users.tau)
        assert (np.asarray(s.choices(None)) == clean).all()
    shown = example_queries(splits["test"], tuple(range(len(episode_index))), space, 2)
    first = splits["test"].queries[0]
    assert [(a, b) for a, b, _ in shown] == [tuple(first[0]), tuple(first[1])]
    assert shown[0][2].startswith(f"Query 1: which do you prefer?  A user who wants {space.words(int(splits['test'].example_preference[0]))} ")
    train_values = space.value_indices[splits["train"].preferences]
    assert all(len(set(train_values[:, n])) == 3 for n in range(3))


def test_split_pairs_keeps_all_preferences_everywhere(write_config):
    config = load_config(write_config("dataset:\n  split: pairs\n", "p"))
    parts = split_preferences(preference_space(config), config)
    assert all(len(parts[name]) == 27 for name in SPLITS)


def test_noisier_users_change_more_choices(tmp_path, write_config):
    config = load_config(write_config("dataset:\n  examples: 6000\n  replicates: 2\n", "noise"))
    space = preference_space(config)
    episode_index = np.repeat(np.arange(2), 15)
    build_dataset(tmp_path, episode_index, _toy_costs(30, space.size, 1), space, config, ChoiceModel(config.users.tau))
    train = load_split(tmp_path, "train")
    clean = np.asarray(train.choices(None))
    changed = [float((np.asarray(train.choices(b)) != clean).mean()) for b in (10.0, 1.0, 0.5)]
    assert changed[0] < changed[1] < changed[2]
    assert (train.example_sequence[::2] == train.example_sequence[1::2]).all()  # replicates sit side by side


def test_consistent_sets_count_identical_answers():
    costs = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 0.0]])  # preferences 0 and 1 agree, 2 differs
    sizes = consistent_set_sizes(answer_codes(np.array([[[0, 1]]]), costs, 0.1))
    assert sizes.tolist() == [[2, 2, 1]]
    assert episode_pairs(np.array([0, 0, 1, 1, 1])).tolist() == [[0, 1], [2, 3], [2, 4], [3, 4]]


@pytest.mark.parametrize("text, message", [
    ("users:\n  betas: [1.0, -0.5]\n", "users.betas[1]': beta -0.5 must be > 0"),
    ("users:\n  betas: [0]\n", "must be > 0"),
    ("dataset:\n  fractions: [0.5, 0.5]\n", "dataset.fractions"),
    ("dataset:\n  split: users\n", "is not one of pairs_and_preferences, pairs"),
    ("preferences:\n  order:\n    feature: fruit_before_bowl\n    values: {early: high}\n", "preferences.order.values.early': expected float"),
])
def test_bad_user_and_dataset_config(write_config, text, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_config(write_config(text))


def test_splits_are_memory_mapped_not_copied(tmp_path):
    from prefstudy.core.artifacts import atomic_save_npz, load_npz

    arrays = {"a": np.arange(24, dtype=np.int16).reshape(4, 6), "f": np.asfortranarray(np.ones((3, 2))),
              "empty": np.zeros((0, 3), dtype=np.float32)}
    atomic_save_npz(tmp_path / "x.npz", **arrays)
    loaded = load_npz(tmp_path / "x.npz")
    for name, array in arrays.items():
        assert np.array_equal(loaded[name], array) and loaded[name].dtype == array.dtype
    assert isinstance(loaded["a"], np.memmap) and not loaded["a"].flags.writeable
    np.savez_compressed(tmp_path / "z.npz", a=arrays["a"])
    with pytest.raises(ArtifactError, match="z.npz: not a valid .npz archive .*compressed"):
        load_npz(tmp_path / "z.npz")


def test_every_reading_calibrates_kappa_on_the_same_examples(write_config):
    """kappa is fitted on the headline split's train examples whatever dataset.split says, so
    the noisy users of two readings differ only by the split."""
    from prefstudy.data.dataset import calibration_examples

    headline = load_config(write_config("dataset:\n  examples: 3000\n", "h"))
    pairs = load_config(write_config("dataset:\n  examples: 3000\n  split: pairs\n", "p"))
    space = preference_space(headline)
    episode_index = np.repeat(np.arange(3), 12)
    costs = _toy_costs(len(episode_index), space.size)
    a = calibration_examples(episode_index, costs, space, headline, 500)
    b = calibration_examples(episode_index, costs, space, pairs, 500)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert len(set(a[2].tolist())) < space.size  # the headline's train preferences only


def test_split_examples_assigns_examples_at_random_and_its_overlap_is_measured(tmp_path, write_config):
    """split: examples (the leaky diagnosis): all preferences and sequences everywhere, the
    grid's examples cut 60/20/20 at random; the share of test examples whose (queries, answers)
    occur in train is measured (and is 0 under the disjoint-pair readings)."""
    from prefstudy.data.dataset import sequences_per_split, split_table

    space = preference_space(load_config(write_config("seed: 0\n", "s")))
    episode_index = np.repeat(np.arange(3), 12)
    costs = _toy_costs(len(episode_index), space.size)
    shares = {}
    for split in ("examples", "pairs"):
        config = load_config(write_config(f"dataset:\n  examples: 3000\n  split: {split}\n", split))
        build_dataset(tmp_path / split, episode_index, costs, space, config, ChoiceModel(config.users.tau))
        parts = {name: load_split(tmp_path / split, name) for name in SPLITS}
        total = sum(len(p) for p in parts.values())
        assert total == sum(sequences_per_split(space, config).values()) * space.size  # the same grid size as pairs
        table = split_table(tmp_path / split, config).set_index("split")
        shares[split] = table["(queries, answers) in train"]
        if split == "examples":
            assert [len(parts[n]) for n in SPLITS] == [round(0.6 * total), round(0.8 * total) - round(0.6 * total),
                                                       total - round(0.8 * total)]
            grid = np.concatenate([parts[n].example_sequence * space.size + parts[n].example_preference for n in SPLITS])
            assert len(np.unique(grid)) == total  # each example of the grid in exactly one split
            assert all(np.array_equal(parts[n].queries, parts["train"].queries) for n in SPLITS)
            test_sequences = set(parts["test"].example_sequence.tolist())
            assert len(test_sequences & set(parts["train"].example_sequence.tolist())) > 0.9 * len(test_sequences)
            assert table.loc["test", "share of examples"] == pytest.approx(0.2, abs=0.01)
        train_keys = set(_queries_and_answers(parts["train"]))  # counted by hand, not by seen_in_train
        by_hand = np.mean([key in train_keys for key in _queries_and_answers(parts["test"])])
        assert shares[split]["test"] == pytest.approx(by_hand) and shares[split]["train"] == 1.0
    assert shares["pairs"]["test"] == 0.0 and shares["examples"]["test"] > 0  # measured: how large depends on the costs


def _queries_and_answers(part):
    """Each example's (queries, noise-free answers) as a plain tuple."""
    queries, answers = np.asarray(part.example_queries()), np.asarray(part.choices(None))
    return [(tuple(queries[m].ravel().tolist()), tuple(answers[m].tolist())) for m in range(len(part))]
