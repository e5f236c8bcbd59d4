import dataclasses

import numpy as np
import pytest
import torch

from prefstudy.core.config import DatasetConfig, StudyConfig, TrainingConfig
from prefstudy.core.errors import ArtifactError
from prefstudy.learning.model import PreferenceNet, head_losses, pool_tensors
from prefstudy.learning.train import Examples, GridPoint, build_model, load_checkpoint, predict, train_one
from prefstudy.planning.kitchen import BOWL, CABS, FRIDGE, FRUIT, ROBOT, TARGETS, Episode, habitat_solution
from prefstudy.planning.trajectory import replay

R = ROBOT
HEADS = (3, 2)


def tiny_pool():
    episode = Episode("e", ())
    base = habitat_solution()
    fruit_first = (
        ("nav_to_receptacle", (FRIDGE, FRUIT, R)), ("open_fridge", (FRIDGE, FRUIT, R)), ("pick", (FRUIT, R)),
        ("nav", (TARGETS[FRUIT], R)), ("place", (FRUIT, TARGETS[FRUIT], R)),
        ("nav_to_receptacle", (CABS[1], BOWL, R)), ("open_cab", (CABS[1], BOWL, R)), ("pick", (BOWL, R)),
        ("nav", (TARGETS[BOWL], R)), ("place", (BOWL, TARGETS[BOWL], R)),
    )
    closing = (*base[:3], ("close_cab_by_name", (CABS[1], R)), *base[3:])
    closing_fruit_first = (*fruit_first[:3], ("close_fridge_by_name", (FRIDGE, R)), *fruit_first[3:])
    return tuple(replay(episode, plan) for plan in (base, fruit_first, closing, closing_fruit_first))


def tiny_config(**training) -> StudyConfig:
    defaults = dict(embedding=8, hidden=16, choice_embedding=4, mlp=64, batch_sizes=(16,), learning_rates=(0.01,),
                    max_epochs=200.0, patience=1000, eval_every=0.5, val_sample=1.0, weight_decay=0.0)
    return StudyConfig(name="tiny", dataset=DatasetConfig(queries=2), training=TrainingConfig(**{**defaults, **training}))


def tiny_examples(n=32, seed=0):
    rng = np.random.default_rng(seed)
    queries = rng.integers(4, size=(4 * n, 2, 2))
    choices = rng.integers(3, size=(4 * n, 2))
    _, first = np.unique(np.concatenate([queries.reshape(4 * n, 4), choices], axis=1), axis=0, return_index=True)
    keep = np.sort(first)[:n]  # distinct inputs, so that a perfect fit exists
    queries, choices = queries[keep], choices[keep]
    values = rng.integers([3, 2], size=(n, 2))
    targets = [np.eye(k, dtype=np.float32)[values[:, i]] for i, k in enumerate(HEADS)]
    return Examples(queries, choices, targets, values), values


def test_shapes_and_deduplicated_encoding_matches_naive():
    pool = pool_tensors(tiny_pool(), with_state=True)
    assert pool.actions.shape == (4, 12) and pool.args.shape == (4, 12, 2) and pool.lengths.tolist() == [11, 10, 12, 11]
    torch.manual_seed(0)
    config = tiny_config(with_state=True)
    model = build_model(config, HEADS, pool)
    queries = torch.randint(0, 4, (64, 2, 2))
    choices = torch.randint(0, 3, (64, 2))
    targets = [torch.softmax(torch.randn(64, k), 1) for k in HEADS]
    fast = model(pool, queries, choices)
    assert [z.shape for z in fast] == [(64, 3), (64, 2)]
    head_losses(fast, targets).sum().backward()
    fast_grads = [p.grad.clone() for p in model.parameters()]
    model.zero_grad()
    slow = model.forward_naive(pool, queries, choices)
    head_losses(slow, targets).sum().backward()
    for a, b in zip(fast, slow):
        assert torch.allclose(a, b, atol=1e-6)
    for a, p in zip(fast_grads, model.parameters()):
        assert torch.allclose(a, p.grad, atol=1e-6)


def test_kl_equals_cross_entropy_up_to_target_entropy():
    logits = [torch.randn(10, 3)]
    onehot = [torch.eye(3)[torch.randint(0, 3, (10,))]]
    assert torch.allclose(head_losses(logits, onehot)[0], torch.nn.functional.cross_entropy(logits[0], onehot[0].argmax(1)))
    pmf = [torch.softmax(torch.randn(10, 3), 1)]
    entropy = -(pmf[0] * pmf[0].log()).sum(1).mean()
    cross_entropy = -(pmf[0] * torch.log_softmax(logits[0], 1)).sum(1).mean()
    assert torch.allclose(head_losses(logits, pmf)[0], cross_entropy - entropy, atol=1e-6)


def test_model_overfits_a_tiny_dataset(tmp_path):
    pool = pool_tensors(tiny_pool(), with_state=False)
    config = tiny_config()
    data, values = tiny_examples()
    result = train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "c.pt", seed=0)
    model = build_model(config, HEADS, pool)
    model.load_state_dict(result.best_state)
    predicted = predict(model, pool, data.queries, data.choices, "cpu")
    assert (predicted == values).all(axis=1).mean() == 1.0


def test_interrupted_training_resumes_to_the_same_result(tmp_path):
    pool = pool_tensors(tiny_pool(), with_state=False)
    config = tiny_config(max_epochs=6.0)
    data, _ = tiny_examples(seed=1)
    point = GridPoint(8, 0.01)
    whole = train_one(config, point, pool, data, data, HEADS, tmp_path / "whole.pt", seed=3)

    class Interrupt(Exception):
        pass

    def stop_after(n):
        seen = []

        def hook(record):
            seen.append(record)
            if len(seen) == n:
                raise Interrupt

        return hook

    with pytest.raises(Interrupt):
        train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=3, on_evaluation=stop_after(5))
    resumed = train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=3)
    assert resumed.history == whole.history
    other_seed = train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=4)
    assert other_seed.history != whole.history  # another run's checkpoint is not resumed
    other_data, _ = tiny_examples(seed=2)
    fresh = train_one(config, point, pool, other_data, other_data, HEADS, tmp_path / "whole.pt", seed=3)
    assert fresh.history != whole.history  # nor is one trained on other data
    for key, value in whole.best_state.items():
        assert torch.equal(value, resumed.best_state[key])


def test_corrupted_checkpoint_is_a_clear_error_and_kept(tmp_path):
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    path = tmp_path / "c.pt"
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(ArtifactError, match=r"c\.pt: checkpoint is damaged .* delete it"):
        train_one(tiny_config(max_epochs=1.0), GridPoint(16, 0.01), pool, data, data, HEADS, path, seed=0)
    assert path.read_bytes() == b"not a checkpoint"
    with pytest.raises(ArtifactError):
        load_checkpoint(path)


def test_training_is_deterministic_for_a_seed(tmp_path):
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    config = tiny_config(max_epochs=2.0)
    a = train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "a.pt", seed=5)
    b = train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "b.pt", seed=5)
    assert a.history == b.history
    assert isinstance(build_model(config, HEADS, pool), PreferenceNet)
    assert dataclasses.asdict(config.training)["patience"] == 1000


def test_shared_first_layer_equals_the_current_forward_in_loss_and_gradients():
    pool = pool_tensors(tiny_pool(), with_state=False)
    torch.manual_seed(0)
    model = build_model(tiny_config(), HEADS, pool)
    rng = np.random.default_rng(0)
    sequences = torch.as_tensor(rng.integers(4, size=(6, 2, 2)))
    queries = sequences[torch.as_tensor(rng.integers(6, size=40))]  # examples share sequences, as in the dataset
    choices = torch.as_tensor(rng.integers(3, size=(40, 2)))
    targets = [torch.softmax(torch.randn(40, k), 1) for k in HEADS]
    grads = []
    for forward in (model.forward, model.forward_shared):
        model.zero_grad()
        loss = head_losses(forward(pool, queries, choices), targets).sum()
        loss.backward()
        grads.append((loss.item(), [p.grad.clone() for p in model.parameters()]))
    assert grads[0][0] == pytest.approx(grads[1][0], abs=1e-5)
    for a, b in zip(grads[0][1], grads[1][1]):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_sampling_by_sequence_visits_every_example_once_in_whole_sequences(tmp_path):
    from prefstudy.learning.train import BatchPlan

    data, _ = tiny_examples()
    sequence = np.repeat(np.arange(8), 4)  # 8 sequences of 4 examples
    data = Examples(data.queries, data.choices, data.targets, data.values, sequence)
    plan = BatchPlan(data, 10, "sequences")  # 10 // 4 = 2 whole sequences per batch
    assert plan.steps_per_epoch == 4
    perm = np.random.default_rng(0).permutation(plan.units)
    batches = [plan.batch(perm, i) for i in range(plan.steps_per_epoch)]
    assert sorted(np.concatenate(batches).tolist()) == list(range(32))
    assert all(len(set(sequence[b].tolist())) == 2 and len(b) == 8 for b in batches)
    independent = BatchPlan(data, 10, "examples")
    assert independent.steps_per_epoch == 4 and independent.batch(np.arange(32), 3).tolist() == [30, 31]
    pool = pool_tensors(tiny_pool(), with_state=False)
    config = tiny_config(max_epochs=3.0, sampling="sequences")
    a = train_one(config, GridPoint(10, 0.01), pool, data, data, HEADS, tmp_path / "a.pt", seed=2)
    b = train_one(config, GridPoint(10, 0.01), pool, data, data, HEADS, tmp_path / "b.pt", seed=2)
    assert a.history == b.history and np.isfinite(a.best_val_loss)
