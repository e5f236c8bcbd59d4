"""The cost scale kappa, the paper-literal choice model, and the kappa fit."""

import hashlib
from pathlib import Path

import numpy as np
import pytest
import torch

from prefstudy.core.config import load_config
from prefstudy.data.calibration import calibration_sample, fit_kappa, paper_pr, pr_curves, pr_expectation
from prefstudy.data.dataset import SPLITS, build_dataset, load_choice_model, load_split
from prefstudy.data.posterior import exact_posterior
from prefstudy.data.targets import group_ids, pmf_targets
from prefstudy.data.users import NONE, ChoiceModel, choice_probabilities, sample_choices
from prefstudy.learning.model import head_losses
from prefstudy.planning.preferences import preference_space

# What kappa = 1 with tau = 0.1 must reproduce for the toy study below: the SHA-256 of every
# integer array of the three splits (pairs, sequences, preferences, choices: identical on every
# CPU), and the exact posterior of the test split, compared to POSTERIOR_TOLERANCE (its
# last bits differ between CPU types: numpy's exp and log are vectorised differently with and
# without AVX-512). Recorded on an Intel Xeon with AVX-512 (2026-12-16); the combined digest
# of the same bytes on the developers' earlier CPU was the code's before kappa existed
# (commit 3a2dcff).
REFERENCE = Path(__file__).parent / "data/kappa_one_reference.npz"
POSTERIOR_TOLERANCE = 1e-12


def toy_study(write_config, text="dataset:\n  examples: 3000\n"):
    config = load_config(write_config(text, "k1"))
    space = preference_space(config)
    rng = np.random.default_rng(0)
    costs = np.round(rng.uniform(-1, 1, size=(36, space.size)) * 5) / 5
    return config, space, costs, np.repeat(np.arange(3), 12)


PRE_KAPPA = "3a2dcff"  # the last commit before kappa existed
PRE_KAPPA_BUILD = """
import hashlib, json, sys
from pathlib import Path
import numpy as np
sys.path.insert(0, sys.argv[1])
from prefstudy.config import load_config
from prefstudy.dataset import SPLITS, build_dataset
from prefstudy.preferences import preference_space
out = Path(sys.argv[2])
(out / "k1.yaml").write_text("dataset:\\n  examples: 3000\\n")
config = load_config(out / "k1.yaml")
space = preference_space(config)
costs = np.round(np.random.default_rng(0).uniform(-1, 1, size=(36, space.size)) * 5) / 5
build_dataset(out, np.repeat(np.arange(3), 12), costs, space, config)
digests = {}
for name in SPLITS:
    arrays = np.load(out / f"{name}.npz")
    digests.update({f"{name}/{k}": hashlib.sha256(arrays[k].tobytes()).hexdigest() for k in arrays.files})
print(json.dumps(digests))
"""


def pre_kappa_digests(folder: Path) -> dict[str, str]:
    """The toy study's integer arrays as the code before kappa builds them: that commit's
    package, from git, run in a process of its own."""
    import io
    import json
    import subprocess
    import sys
    import tarfile

    root = Path(__file__).resolve().parent.parent
    archive = subprocess.run(["git", "-C", str(root), "archive", PRE_KAPPA, "prefstudy"], capture_output=True)
    if archive.returncode != 0:
        pytest.skip(f"commit {PRE_KAPPA} (the code before kappa) is not in this clone's history")
    tarfile.open(fileobj=io.BytesIO(archive.stdout)).extractall(folder / "code", filter="data")
    (folder / "data").mkdir()
    built = subprocess.run([sys.executable, "-c", PRE_KAPPA_BUILD, str(folder / "code"), str(folder / "data")],
                           capture_output=True, text=True, timeout=600, cwd=folder)
    assert built.returncode == 0, built.stderr[-2000:]
    return json.loads(built.stdout.splitlines()[-1])


def test_kappa_one_reproduces_the_data_from_before_kappa(tmp_path, write_config):
    """kappa = 1 gives byte for byte the integer arrays that the code before kappa (commit
    3a2dcff, run from git) gives; the pinned reference holds the same digests, and the exact
    posterior the reference recorded."""
    config, space, costs, episode_index = toy_study(write_config)
    build_dataset(tmp_path, episode_index, costs, space, config, ChoiceModel(0.1, 1.0))
    reference = np.load(REFERENCE)
    wanted = dict(zip(reference["arrays"].tolist(), reference["digests"].tolist()))
    found = {}
    for name in SPLITS:
        arrays = np.load(tmp_path / f"{name}.npz")
        found.update({f"{name}/{k}": hashlib.sha256(arrays[k].tobytes()).hexdigest() for k in arrays.files})
    before_kappa = pre_kappa_digests(tmp_path / "pre_kappa")
    assert set(before_kappa) == set(wanted) and [k for k in before_kappa if found.get(k) != before_kappa[k]] == []
    assert before_kappa == wanted  # the pinned reference is the code-before-kappa's data
    test = load_split(tmp_path, "test")
    posterior = exact_posterior(np.asarray(test.queries), np.asarray(test.example_sequence), np.asarray(test.choices(1.0)),
                                costs, 1.0, load_choice_model(tmp_path))
    np.testing.assert_allclose(posterior, reference["posterior"], rtol=POSTERIOR_TOLERANCE, atol=POSTERIOR_TOLERANCE)


def test_kappa_scales_the_noise_and_leaves_the_noise_free_user_alone():
    diff = np.linspace(-1, 1, 41)
    zeros = np.zeros_like(diff)
    np.testing.assert_array_equal(choice_probabilities(zeros, diff, None, 0.1, kappa=3.0), choice_probabilities(zeros, diff, None, 0.1))
    np.testing.assert_allclose(choice_probabilities(zeros, diff, 2.0, 0.1, kappa=3.0), choice_probabilities(zeros, diff, 6.0, 0.1))


def test_boltzmann_two_never_says_no_preference_and_follows_its_formula():
    rng = np.random.default_rng(1)
    diffs = np.array([-0.5, 0.0, 0.2, 1.0])  # cost_b - cost_a, with an exact tie
    n = 40_000
    cost_b = np.repeat(diffs, n)
    draws = sample_choices(np.zeros_like(cost_b), cost_b, 1.0, 0.1, rng, kappa=2.0, model="boltzmann_two")
    assert not (draws == NONE).any()
    for k, d in enumerate(diffs):
        picked_a = int((draws[k * n : (k + 1) * n] == 0).sum())
        p = 1.0 / (1.0 + np.exp(-2.0 * d))  # P(a) = sigmoid(beta * kappa * (cost_b - cost_a))
        expected = np.array([n * p, n * (1 - p)])
        chi2 = float((((np.array([picked_a, n - picked_a]) - expected) ** 2) / expected).sum())
        assert chi2 < 10.83  # chi-square, 1 degree of freedom, p = 0.001
    assert choice_probabilities(np.zeros(1), np.zeros(1), 5.0, 0.1, model="boltzmann_two")[0].tolist() == [0.5, 0.5, 0.0]


def test_the_kappa_fit_recovers_a_known_kappa(write_config):
    config, space, costs, _ = toy_study(write_config)
    rng = np.random.default_rng(3)
    sequences = np.stack([rng.choice(36, size=(10, 2), replace=False) for _ in range(300)])
    example_sequence = np.repeat(np.arange(300), 8)
    true = rng.integers(space.size, size=len(example_sequence))
    betas = (10.0, 1.0, 0.5)
    # the "paper" is a study at kappa = 2.5, measured on other noise draws than the fit's
    generated = calibration_sample(sequences, example_sequence, true, costs, 0.1, 3, 8, np.random.default_rng(4))
    target = {(m, r["beta_eval"]): r[m] for r in pr_curves(generated, betas, np.array([2.5]), 0.1, "three_outcome")
              for m in ("TPR", "AOR")}
    fit = fit_kappa(calibration_sample(sequences, example_sequence, true, costs, 0.1, 3, 8, np.random.default_rng(5)),
                    betas, 0.1, "three_outcome", target)
    assert fit["kappa"] == pytest.approx(2.5, rel=0.1)
    assert max(abs(v) for v in fit["residuals"].values()) < 0.02


def test_pr_expectation_counts_the_fallback():
    codes = np.array([[0, 0, 1]])  # one sequence of one query: preferences 0 and 1 answer a, 2 answers b
    choices = np.array([[[0], [1], [2]]])  # (R=1, M=3, L=1): a, b, and "none" (no one answers none)
    out = pr_expectation(codes, np.zeros(3, np.int64), np.array([0, 2, 1]), choices)
    # example 0: {0, 1}, true 0 -> 1/2; example 1: {2}, true 2 -> 1; example 2: fallback to all 3 -> 1/3
    assert out["TPR"] == pytest.approx((0.5 + 1 + 1 / 3) / 3)
    assert out["fallback"] == pytest.approx(1 / 3)


def test_the_paper_pr_file_names_its_source():
    """Every row of the PR reference names the paper's Table I, column PR (the first in full),
    and its numbers are the PR cells of the paper's Table I file."""
    import csv

    from prefstudy.data.calibration import PAPER_PR
    from prefstudy.evaluation.paper import paper_table1

    with open(PAPER_PR, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8 and all(r["source"].startswith("Narcomey et al.") and "Table I, column PR" in r["source"] for r in rows)
    assert "Learning Human Preferences Over Robot Behavior as Soft Planning Constraints" in rows[0]["source"]
    table = paper_table1()
    target = paper_pr()
    assert target == {(r.metric, r.beta_eval): r.paper for r in table[table.model == "PR"].itertuples()}
    assert target[("TPR", "10")] == 0.53 and target[("AOR", "0.5")] == 0.07


def test_single_target_and_distribution_share_their_expected_gradient(tmp_path, write_config):
    """Over a group of examples with identical inputs, the summed single-target cross-entropy
    is the group size times the cross-entropy to the noise-free PMF (on a generated dataset)."""
    config, space, costs, episode_index = toy_study(write_config, "dataset:\n  examples: 3000\n  split: pairs\n")
    build_dataset(tmp_path, episode_index, costs, space, config, ChoiceModel(0.1, 1.0))
    train = load_split(tmp_path, "train")
    values = space.value_indices[np.asarray(train.example_preference)]
    group, size = group_ids(train.example_queries(), train.choices(None))
    pmfs = pmf_targets(group, values, space.head_sizes)
    big = int(np.argmax(size))
    members = np.flatnonzero(group == big)
    assert len(members) > 1
    logits = [torch.randn(1, k, dtype=torch.float64, requires_grad=True) for k in space.head_sizes]
    onehot = [torch.from_numpy(np.eye(k)[values[members, n]]) for n, k in enumerate(space.head_sizes)]
    summed = sum(head_losses([z.expand(len(members), -1)], [t]).sum() * len(members) for z, t in zip(logits, onehot))
    pmf = [torch.from_numpy(p[members[:1]].astype(np.float64)) for p in pmfs]
    # KL = cross-entropy - entropy(PMF): add the entropy back to compare cross-entropies
    entropy = sum(float(-(p[p > 0] * torch.log(p[p > 0])).sum()) for p in pmf)
    distribution = sum(head_losses([z], [p]).sum() for z, p in zip(logits, pmf))
    assert float(summed.detach()) == pytest.approx(len(members) * (float(distribution.detach()) + entropy), rel=1e-9)
    grad_single = torch.autograd.grad(summed, logits)
    grad_pmf = torch.autograd.grad(distribution * len(members), logits)
    for a, b in zip(grad_single, grad_pmf):
        torch.testing.assert_close(a, b)
