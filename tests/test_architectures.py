"""The set and compositional architectures, selection by TPR, and the loss weights kept."""

import numpy as np
import pytest
import torch
from test_training import HEADS, tiny_config, tiny_examples, tiny_pool

from prefstudy.core.config import StudyConfig, load_config
from prefstudy.data.posterior import exact_posterior, marginals
from prefstudy.data.users import choice_probabilities, sample_choices
from prefstudy.learning.model import (
    CompositionalPreferenceNet,
    PoolTensors,
    SetPreferenceNet,
    choice_log_likelihood,
    pool_tensors,
)
from prefstudy.learning.train import GridPoint, build_model, train_one
from prefstudy.planning.preferences import cost_matrix, preference_space, value_index_table
from tests.optimizer_steps import optimizer_steps


def true_feature_setup(beta, tau=0.1, seed=0):
    space = preference_space(StudyConfig(name="t"))
    rng = np.random.default_rng(seed)
    features = rng.uniform(-1, 1, size=(12, len(space.head_sizes)))
    features[3] = features[4]  # an exact tie, so "no preference" occurs without noise too
    costs = cost_matrix(features, space)
    queries = rng.integers(12, size=(40, 10, 2))
    true = rng.integers(space.size, size=40)
    cost_a, cost_b = costs[queries[..., 0], true[:, None]], costs[queries[..., 1], true[:, None]]
    choices = sample_choices(cost_a, cost_b, beta, tau, rng)
    return space, features, costs, queries, choices


@pytest.mark.parametrize("beta", [10.0, 1.0, 0.5])
def test_compositional_head_with_the_true_features_is_the_exact_posterior(beta):
    space, features, costs, queries, choices = true_feature_setup(beta)
    model = CompositionalPreferenceNet.__new__(CompositionalPreferenceNet)
    torch.nn.Module.__init__(model)
    model._build(_model_config(len(space.head_sizes)), 10, space.head_sizes)
    with torch.no_grad():
        for n, (emb, sub) in enumerate(zip(model.values, space.sub_preferences)):
            emb.weight.zero_()
            emb.weight[:, n] = torch.tensor(sub.weights, dtype=torch.float64).float()
        model.double()
        model.raw_beta.copy_(torch.log(torch.expm1(torch.tensor(beta, dtype=torch.float64))))
        model.raw_tau.copy_(torch.log(torch.expm1(torch.tensor(0.1 - 1e-6, dtype=torch.float64))))
        g = torch.from_numpy(features)[torch.from_numpy(queries)]  # (M, L, 2, N)
        log_post = model.log_posterior(g, torch.from_numpy(choices.astype(np.int64)))
        heads = model._combine_features(g, torch.from_numpy(choices.astype(np.int64)))
    expected = exact_posterior(queries, np.arange(len(queries)), choices, costs, beta, 0.1)
    np.testing.assert_allclose(np.exp(log_post.numpy()), expected, atol=1e-6)
    for got, want in zip(heads, marginals(expected, space.value_indices, space.head_sizes)):
        np.testing.assert_allclose(np.exp(got.numpy()), want, atol=1e-6)
    assert value_index_table(space.head_sizes).tolist() == space.value_indices.tolist()


def _model_config(features):
    from prefstudy.learning.train import model_config

    return model_config(tiny_config(features=features).training)


def test_stable_choice_likelihood_matches_the_simulator():
    diff = torch.linspace(-3, 3, 61, dtype=torch.float64)[None, :, None]  # (1, 61, 1)
    for beta, tau in ((10.0, 0.1), (0.5, 0.3), (200.0, 0.05)):
        want = choice_probabilities(np.zeros(61), diff.numpy()[0, :, 0], beta, tau)  # (61, 3)
        for c in range(3):
            choices = torch.full((1, 61), c)
            got = torch.stack([choice_log_likelihood(diff[:, i : i + 1], choices[:, i : i + 1], torch.tensor(beta), torch.tensor(tau))
                               for i in range(61)]).exp().reshape(-1).numpy()
            np.testing.assert_allclose(got, want[:, c], rtol=1e-6, atol=1e-12)


def test_set_model_ignores_the_order_of_the_queries():
    pool = pool_tensors(tiny_pool(), with_state=False)
    torch.manual_seed(0)
    model = build_model(tiny_config(), HEADS, pool, "set")
    assert isinstance(model, SetPreferenceNet)
    queries = torch.randint(0, 4, (8, 2, 2))
    choices = torch.randint(0, 3, (8, 2))
    order = torch.tensor([1, 0])
    for a, b in zip(model(pool, queries, choices), model(pool, queries[:, order], choices[:, order])):
        torch.testing.assert_close(a, b)


def test_compositional_outputs_are_normalised_log_marginals():
    pool = pool_tensors(tiny_pool(), with_state=False)
    model = build_model(tiny_config(), HEADS, pool, "compositional")
    out = model(pool, torch.randint(0, 4, (8, 2, 2)), torch.randint(0, 3, (8, 2)))
    for z in out:
        torch.testing.assert_close(z.exp().sum(dim=1), torch.ones(8))


@pytest.mark.parametrize("architecture", ["set", "compositional"])
def test_new_architectures_fit_and_resume(tmp_path, architecture):
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    config = tiny_config(max_epochs=3.0)
    with optimizer_steps() as first:
        a = train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "a.pt", seed=1, architecture=architecture)
    with optimizer_steps() as again:
        b = train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "a.pt", seed=1, architecture=architecture)
    assert a.history == b.history and np.isfinite(a.best_val_loss)
    # the second call resumed the finished run from its checkpoint: it took no step (a retrain takes as many)
    assert len(first) == a.history[-1]["step"] and again == []


def test_selection_by_tpr_keeps_the_best_tpr_state_and_its_loss_weights(tmp_path):
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    config = tiny_config(max_epochs=20.0, selection="tpr", weight_decay=0.5)
    result = train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "t.pt", seed=0)
    tprs = [r["val_tpr"] for r in result.history]
    best = int(np.argmax(tprs))  # the first evaluation with the highest TPR is the one kept
    assert result.best_val_loss == pytest.approx(result.history[best]["val_loss"])
    saved = torch.load(tmp_path / "t.pt", weights_only=False)
    kept = torch.exp(-saved["state"]["kept"]["tpr"]["weights"]["log_variance"]).numpy()
    np.testing.assert_allclose(result.alphas, kept)
    # weight decay acts on the network only: the log-variances' group has none
    assert [g["weight_decay"] for g in saved["optimizer"]["param_groups"]] == [0.5, 0.0]


def test_model_names_carry_their_architecture(tmp_path):
    from prefstudy.core.errors import ConfigError
    from prefstudy.learning.training_stage import ModelSpec

    spec = ModelSpec.parse("compositional_noisy_distribution_0.5")
    assert (spec.architecture, spec.supervision, spec.beta) == ("compositional", "noisy_distribution", 0.5)
    assert ModelSpec.parse("single_none").architecture == "concat"
    assert ModelSpec.parse("single_none", "set").architecture == "set"
    path = tmp_path / "bad.yaml"
    path.write_text("training:\n  models: [compositonal_single_10]\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: key 'training.models\[0\]'.*architecture one of concat, set, compositional"):
        load_config(path)


def test_each_rule_keeps_its_best_state_in_the_same_run(tmp_path):
    # patience beyond the run: both configurations train the same steps, so the state one
    # keeps for the other rule is the state the other configuration selects
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    by_loss = train_one(tiny_config(max_epochs=10.0, selection="loss"), GridPoint(16, 0.01), pool, data, data, HEADS,
                        tmp_path / "l.pt", seed=0)
    by_tpr = train_one(tiny_config(max_epochs=10.0, selection="tpr"), GridPoint(16, 0.01), pool, data, data, HEADS,
                       tmp_path / "t.pt", seed=0)
    history = by_loss.history
    assert by_loss.kept["loss"].step == history[int(np.argmin([r["val_loss"] for r in history]))]["step"]
    assert by_loss.kept["tpr"].step == history[int(np.argmax([r["val_tpr"] for r in history]))]["step"]
    assert {rule: k.step for rule, k in by_loss.kept.items()} == {rule: k.step for rule, k in by_tpr.kept.items()}
    for name, tensor in by_tpr.best_state.items():
        torch.testing.assert_close(by_loss.kept["tpr"].state[name], tensor, rtol=0, atol=0)
    assert by_loss.best_state is by_loss.kept["loss"].state


def test_an_architecture_can_have_its_own_epoch_cap(tmp_path):
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    config = tiny_config(max_epochs=2.0, max_epochs_by_architecture={"set": 4.0})
    runs = {a: train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / f"{a}.pt", seed=0, architecture=a)
            for a in ("set", "concat")}
    assert runs["set"].history[-1]["epoch"] == pytest.approx(4.0)
    assert runs["concat"].history[-1]["epoch"] == pytest.approx(2.0)


def random_pool(n: int = 30, longest: int = 30, seed: int = 0) -> PoolTensors:
    """A pool of ``n`` token sequences of 1..``longest`` steps (both extremes included)."""
    rng = np.random.default_rng(seed)
    lengths = np.concatenate([[1, longest], rng.integers(1, longest + 1, size=n - 2)])
    actions = np.zeros((n, longest), np.int64)
    args = np.zeros((n, longest, 2), np.int64)
    for i, length in enumerate(lengths):
        actions[i, :length] = rng.integers(1, 8, size=length)
        args[i, :length] = rng.integers(1, 10, size=(length, 2))
    return PoolTensors(torch.as_tensor(actions), torch.as_tensor(args), None, torch.as_tensor(lengths))


@pytest.mark.parametrize("pool_name", ["tiny, with state", "random lengths 1-30"])
def test_the_fused_encoder_equals_the_packed_bilstm_in_outputs_and_gradients(pool_name):
    if pool_name.startswith("tiny"):
        pool, config = pool_tensors(tiny_pool(), with_state=True), tiny_config(with_state=True)
    else:
        pool, config = random_pool(), tiny_config(embedding=64, hidden=128)  # the paper's encoder sizes
    torch.manual_seed(0)
    encoder = build_model(config, HEADS, pool).encoder
    ids = torch.as_tensor(np.random.default_rng(1).integers(len(pool.lengths), size=50))  # repeats, any order
    weight = torch.randn(50, 2 * config.training.hidden)
    results = []
    for encode in (encoder.forward, encoder.forward_packed):
        encoder.zero_grad()
        out = encode(pool, ids)
        (out * weight).sum().backward()
        results.append((out.detach(), {name: p.grad.clone() for name, p in encoder.named_parameters()}))
    (fused, fused_grads), (packed, packed_grads) = results
    torch.testing.assert_close(fused, packed, atol=1e-5, rtol=1e-5)
    assert fused_grads.keys() == packed_grads.keys()
    for name, grad in packed_grads.items():
        torch.testing.assert_close(fused_grads[name], grad, atol=1e-5, rtol=1e-5, msg=name)
    # the parameters are nn.LSTM's own: checkpoints of the packed encoder load unchanged
    assert [n for n in encoder.state_dict() if n.startswith("lstm.")] == [
        f"lstm.{w}_l0{s}" for s in ("", "_reverse") for w in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")]


def test_the_learned_posterior_after_any_number_of_queries_is_the_product_of_answer_probabilities():
    """What active selection on the learned posterior relies on: the compositional model's posterior
    after k queries equals the normalised product of its per-query answer probabilities, for every k,
    and the answer probabilities are symmetric in the order the pair is shown."""
    pool = pool_tensors(tiny_pool(), with_state=False)
    torch.manual_seed(3)
    model = build_model(tiny_config(), HEADS, pool, "compositional").eval()
    generator = torch.Generator().manual_seed(0)
    queries = torch.randint(0, 4, (6, 5, 2), generator=generator)
    choices = torch.randint(0, 3, (6, 5), generator=generator)
    with torch.no_grad():
        probabilities = model.answer_probabilities(pool, queries.reshape(-1, 2)).reshape(6, 5, -1, 3)
        torch.testing.assert_close(probabilities.sum(dim=-1), torch.ones(probabilities.shape[:-1]))
        for k in range(1, 6):
            picked = probabilities[:, :k].gather(3, choices[:, :k, None, None].expand(6, k, probabilities.shape[2], 1))[..., 0]
            product = torch.softmax(picked.log().sum(dim=1), dim=1)
            torch.testing.assert_close(model.posterior(pool, queries[:, :k], choices[:, :k]), product, rtol=1e-4, atol=1e-6)
        swapped = model.answer_probabilities(pool, queries.reshape(-1, 2).flip(1)).reshape(6, 5, -1, 3)
        torch.testing.assert_close(swapped[..., [1, 0, 2]], probabilities, rtol=1e-4, atol=1e-6)
