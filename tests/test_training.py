import numpy as np
import pytest
import torch

from prefstudy.core.config import DatasetConfig, StudyConfig, TrainingConfig
from prefstudy.core.errors import ArtifactError
from prefstudy.learning.examples import Examples
from prefstudy.learning.model import head_losses, pool_tensors
from prefstudy.learning.train import GridPoint, build_model, checkpoint_key, load_checkpoint, predict, train_one
from prefstudy.planning.kitchen import BOWL, CABS, FRIDGE, FRUIT, ROBOT, TARGETS, Episode, habitat_solution
from prefstudy.planning.trajectory import replay
from tests.optimizer_steps import optimizer_steps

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
    saved = load_checkpoint(tmp_path / "resumed.pt")["state"]["step"]
    with optimizer_steps() as steps:
        resumed = train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=3)
    assert resumed.history == whole.history
    # the optimiser's state came back: a run that retrained from scratch (same bytes) starts at 1
    assert saved == whole.history[4]["step"] and steps[0] == saved + 1 and len(steps) == whole.history[-1]["step"] - saved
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
    for name, tensor in a.best_state.items():
        assert tensor.numpy().tobytes() == b.best_state[name].numpy().tobytes(), name
    other = train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "c.pt", seed=6)
    assert other.history != a.history  # the seed decides the run: equality above is not a constant


def test_early_stopping_ends_a_run_patience_evaluations_after_its_best(tmp_path):
    # validation data unlike the training data: its loss turns up while training keeps fitting
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples(seed=0)
    val, _ = tiny_examples(seed=7)
    config = tiny_config(max_epochs=200.0, patience=4)
    result = train_one(config, GridPoint(16, 0.01), pool, data, val, HEADS, tmp_path / "p.pt", seed=0)
    losses = [r["val_loss"] for r in result.history]
    best = int(np.argmin(losses))  # the first evaluation with the lowest loss is the one kept
    assert len(losses) - 1 - best == 4
    assert result.history[-1]["epoch"] < 200.0  # ended by patience, not by the epoch cap
    assert result.best_val_loss == losses[best]


def test_shared_first_layers_equal_the_current_forward_in_loss_and_gradients():
    pool = pool_tensors(tiny_pool(), with_state=False)
    torch.manual_seed(0)
    model = build_model(tiny_config(), HEADS, pool)
    rng = np.random.default_rng(0)
    sequences = torch.as_tensor(rng.integers(4, size=(6, 2, 2)))
    queries = sequences[torch.as_tensor(rng.integers(6, size=40))]  # examples share sequences, as in the dataset
    choices = torch.as_tensor(rng.integers(3, size=(40, 2)))
    targets = [torch.softmax(torch.randn(40, k), 1) for k in HEADS]
    grads = []
    for forward in (model.forward, model.forward_shared, model.forward_slots):
        model.zero_grad()
        logits = forward(pool, queries, choices)
        loss = head_losses(logits, targets).sum()
        loss.backward()
        grads.append((loss.item(), [z.detach() for z in logits], [p.grad.clone() for p in model.parameters()]))
    reference = grads[0]
    for other in grads[1:]:
        assert other[0] == pytest.approx(reference[0], abs=1e-5)
        for a, b in zip(reference[1] + reference[2], other[1] + other[2]):
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
        # every parameter of the first layer gets a gradient that is not zero (a block dropped would be)
        assert all(g.abs().sum() > 0 for g in other[2])


def test_validation_and_prediction_take_the_slots_for_large_chunks_with_the_plain_forwards_numbers(monkeypatch):
    from prefstudy.learning import train

    pool = pool_tensors(tiny_pool(), with_state=False)  # 4 trajectories: slots from 16 examples a chunk
    torch.manual_seed(0)
    model = build_model(tiny_config(), HEADS, pool).eval()
    data, _ = tiny_examples()
    index = np.arange(32)
    calls = []
    slots = model.forward_slots
    monkeypatch.setattr(model, "forward_slots", lambda *a: calls.append(len(a[2])) or slots(*a))
    fast = train.validation_metrics(model, pool, data, index, "cpu", batch=20)
    predicted = predict(model, pool, data.queries, data.choices, "cpu", batch=20)
    assert calls == [20, 20]  # the chunks of 12 take the plain forward
    monkeypatch.setattr(train, "inference_forward", lambda model, examples, trajectories: model.forward)
    plain = train.validation_metrics(model, pool, data, index, "cpu", batch=20)
    assert fast["loss"] == pytest.approx(plain["loss"], abs=1e-6) and fast["tpr"] == plain["tpr"]
    assert (predicted == predict(model, pool, data.queries, data.choices, "cpu", batch=20)).all()
    assert calls == [20, 20]


def test_sampling_by_sequence_visits_every_example_once_in_whole_sequences(tmp_path):
    from prefstudy.learning.examples import BatchPlan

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


class Interrupted(Exception):
    pass


def counting(stop_at: int | None = None):
    """An ``on_evaluation`` hook that records every evaluation (and interrupts at ``stop_at``)."""
    seen: list[dict] = []

    def hook(record):
        seen.append(record)
        if len(seen) == stop_at:
            raise Interrupted

    return hook, seen


def counting_steps(monkeypatch) -> list[int]:
    """Counts optimizer steps (one per training step) from now on."""
    calls: list[int] = []
    original = torch.optim.AdamW.step

    def step(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.AdamW, "step", step)
    return calls


def test_a_resumed_run_performs_only_the_remaining_steps_and_evaluations(tmp_path, capsys, monkeypatch):
    pool = pool_tensors(tiny_pool(), with_state=False)
    config = tiny_config(max_epochs=6.0)
    data, _ = tiny_examples(seed=1)
    point = GridPoint(8, 0.01)
    whole = train_one(config, point, pool, data, data, HEADS, tmp_path / "whole.pt", seed=3)
    hook, _ = counting(stop_at=5)
    with pytest.raises(Interrupted):
        train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=3, on_evaluation=hook)
    capsys.readouterr()
    steps = counting_steps(monkeypatch)
    hook, seen = counting()
    resumed = train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=3, on_evaluation=hook)
    checkpoint_step = whole.history[4]["step"]
    assert f"resumed.pt: resumed at step {checkpoint_step} (5 evaluations done)" in capsys.readouterr().out
    # a run that ignored its checkpoint would train every step and make every evaluation again
    assert seen == whole.history[5:]
    assert len(steps) == whole.history[-1]["step"] - checkpoint_step
    assert resumed.history == whole.history


def test_checkpoints_every_few_seconds_resume_from_the_last_written_and_end_the_same(tmp_path, capsys, monkeypatch):
    from prefstudy.learning import train

    pool = pool_tensors(tiny_pool(), with_state=False)
    config = tiny_config(max_epochs=6.0, checkpoint_every_s=2.5)
    data, _ = tiny_examples(seed=1)
    point = GridPoint(8, 0.01)
    whole = train_one(config, point, pool, data, data, HEADS, tmp_path / "whole.pt", seed=3)
    clock = iter(range(10_000))  # each reading of the clock one second later
    monkeypatch.setattr(train.time, "monotonic", lambda: float(next(clock)))
    hook, _ = counting(stop_at=5)
    with pytest.raises(Interrupted):
        train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=3, on_evaluation=hook)
    capsys.readouterr()
    # the clock reads 1, 2, 3 s at evaluations 1-3: only the third is written, then 2 s pass by the fifth
    resumed = train_one(config, point, pool, data, data, HEADS, tmp_path / "resumed.pt", seed=3)
    assert f"resumed.pt: resumed at step {whole.history[2]['step']} (3 evaluations done)" in capsys.readouterr().out
    assert resumed.history == whole.history
    assert set(resumed.seconds) == set(train.PHASES) and resumed.seconds["steps"] > 0


def test_a_checkpoint_of_other_training_code_is_not_resumed(tmp_path, capsys, monkeypatch):
    from prefstudy.learning import train

    pool = pool_tensors(tiny_pool(), with_state=False)
    config = tiny_config(max_epochs=2.0)
    data, _ = tiny_examples()
    point = GridPoint(16, 0.01)
    first = train_one(config, point, pool, data, data, HEADS, tmp_path / "c.pt", seed=0)
    hook, seen = counting()
    train_one(config, point, pool, data, data, HEADS, tmp_path / "c.pt", seed=0, on_evaluation=hook)
    assert seen == [] and "resumed at step" in capsys.readouterr().out  # a finished run's checkpoint: nothing left to do
    edited = tmp_path / "train.py"
    edited.write_text(train.TRAINING_SOURCES[-1].read_text() + "\n# an edit to the training loop\n")
    monkeypatch.setattr(train, "TRAINING_SOURCES", (*train.TRAINING_SOURCES[:-1], edited))
    retrained = train_one(config, point, pool, data, data, HEADS, tmp_path / "c.pt", seed=0, on_evaluation=hook)
    assert "c.pt: written by another run" in capsys.readouterr().out
    assert seen == first.history == retrained.history  # every evaluation made again, from the start


def test_a_checkpoint_of_another_pool_is_not_resumed(tmp_path, capsys):
    pool = pool_tensors(tiny_pool(), with_state=False)
    config = tiny_config(max_epochs=1.0)
    data, _ = tiny_examples()
    train_one(config, GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "c.pt", seed=0)
    reordered = pool_tensors(tiny_pool()[::-1], with_state=False)  # the same ids, other trajectories
    hook, seen = counting()
    train_one(config, GridPoint(16, 0.01), reordered, data, data, HEADS, tmp_path / "c.pt", seed=0, on_evaluation=hook)
    assert "written by another run" in capsys.readouterr().out and len(seen) == 2


def test_bf16_without_native_support_is_refused_in_one_line(tmp_path, monkeypatch):
    from prefstudy.core.errors import ConfigError
    from prefstudy.learning import train

    monkeypatch.setattr(train, "bf16_supported", lambda device: False)
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    with pytest.raises(ConfigError, match=r"^key 'training\.precision': bf16 needs native bfloat16 .*set training\.precision: fp32") as error:
        train_one(tiny_config(precision="bf16"), GridPoint(16, 0.01), pool, data, data, HEADS, tmp_path / "c.pt", seed=0)
    assert "\n" not in str(error.value) and not (tmp_path / "c.pt").exists()


def test_precision_is_a_config_key(tmp_path):
    from prefstudy.core.config import load_config
    from prefstudy.core.errors import ConfigError

    path = tmp_path / "p.yaml"
    path.write_text("training:\n  precision: bf16\n")
    assert load_config(path).training.precision == "bf16"
    assert load_config("configs/default.yaml").training.precision == "fp32"
    path.write_text("training:\n  precision: fp16\n")
    with pytest.raises(ConfigError, match=r"key 'training.precision': 'fp16' is not one of fp32, bf16"):
        load_config(path)


def test_bf16_training_is_deterministic_and_another_run_than_fp32(tmp_path, monkeypatch, capsys):
    from prefstudy.learning import train

    if not train.bf16_supported("cpu"):
        # emulated where the CPU has no native bf16 (slower, the same rounding): without oneDNN's
        # fused LSTM, which has no bf16 kernel there
        monkeypatch.setattr(train, "bf16_supported", lambda device: True)
        monkeypatch.setattr(torch.backends.mkldnn, "enabled", False)
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    point = GridPoint(16, 0.01)
    fp32 = train_one(tiny_config(max_epochs=2.0), point, pool, data, data, HEADS, tmp_path / "c.pt", seed=0)
    a = train_one(tiny_config(max_epochs=2.0, precision="bf16"), point, pool, data, data, HEADS, tmp_path / "c.pt", seed=0)
    assert "written by another run" in capsys.readouterr().out  # precision is part of the run's identity
    b = train_one(tiny_config(max_epochs=2.0, precision="bf16"), point, pool, data, data, HEADS, tmp_path / "b.pt", seed=0)
    assert a.history == b.history != fp32.history
    for name, tensor in a.best_state.items():
        assert tensor.dtype == torch.float32  # fp32 master weights
        assert tensor.numpy().tobytes() == b.best_state[name].numpy().tobytes(), name
    assert abs(a.history[-1]["val_loss"] - fp32.history[-1]["val_loss"]) < 0.1  # the same training, rounded


def test_a_bf16_config_on_a_cpu_without_bf16_is_refused_before_any_stage(tmp_path):
    import subprocess
    import sys

    from prefstudy.learning.train import bf16_supported
    from tests.conftest import ROOT

    if bf16_supported("cpu"):
        pytest.skip("this CPU has native bf16")
    config = tmp_path / "bf16.yaml"
    config.write_text((ROOT / "configs/smoke.yaml").read_text().replace("training:\n", "training:\n  precision: bf16\n", 1))
    env = {**__import__("os").environ, "PREFSTUDY_DATA": str(tmp_path / "data")}
    result = subprocess.run([sys.executable, "-m", "prefstudy", "run", "--config", str(config), "--runs-dir", str(tmp_path / "runs")],
                            cwd=ROOT, capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 2 and "key 'training.precision': bf16 needs native bfloat16" in result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "data").exists()  # refused before stage 01


def test_a_checkpoints_identity_leaves_out_scheduling_and_the_grids_other_points():
    pool = pool_tensors(tiny_pool(), with_state=False)
    data, _ = tiny_examples()
    point = GridPoint(16, 0.01)

    def key(config, p=point, seed=0):
        return checkpoint_key(config, p, pool, data, data, HEADS, seed, "concat")

    base = key(tiny_config())
    rescheduled = tiny_config(batch_sizes=(16, 64), learning_rates=(0.01, 0.1), parallel=3, checkpoint_every_s=30.0,
                              models=("single_none",))
    assert key(rescheduled) == base  # the grid's other points, the models listed and the scheduling
    assert key(tiny_config(weight_decay=0.1)) != base and key(tiny_config(threads=2)) != base
    assert key(tiny_config(), GridPoint(64, 0.01)) != base and key(tiny_config(), seed=1) != base
