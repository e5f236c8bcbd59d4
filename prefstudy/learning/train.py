"""Training (paper Sec. IV-C): AdamW, fast early stopping, grid search, resumable checkpoints.

Every evaluation (each ``eval_every`` of an epoch, on a random ``val_sample`` of the
validation split) writes a checkpoint atomically: model, optimizer, loss weights, the best
state so far under each selection rule, the early-stopping counter, the epoch's permutation and position, and the
states of both random generators. A run that finds its checkpoint resumes from it and ends
exactly where an uninterrupted run would (CPU, deterministic algorithms). A checkpoint of
another run is not resumed: training starts over and replaces it. "Another run" is one of other
code, data or settings: the key holds the hash of the sources that decide training
(:data:`TRAINING_SOURCES`) and torch's version, the pool's tokens and every input and target,
and the training config (precision included), grid point, seed and architecture. A resumed run
prints ``resumed at step N``. ``training.checkpoint_every_s`` > 0 writes the checkpoint at the
first evaluation that many seconds after the last one written (and at the run's end) instead: a
resumed run still ends where an uninterrupted one would, it only redoes more steps. Each run
records where its wall time went (:data:`PHASES`, summed over every session that trained it,
up to its last checkpoint). ``training.precision: bf16`` runs the forward pass under bfloat16
autocast; weights, optimizer state, losses and validation stay fp32. On CUDA, LSTM kernels are not bit-deterministic, so a resumed GPU run
matches an uninterrupted one only up to floating-point noise.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
import json
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..core import streams
from ..core.artifacts import atomic_write_bytes
from ..core.config import CHECKPOINT_NOT_KEYS, StudyConfig, TrainingConfig
from ..core.errors import ArtifactError, ConfigError
from .examples import BatchPlan, Examples
from .model import ARCHITECTURES, ModelConfig, PoolTensors, PreferenceNet, UncertaintyWeights, head_losses


@dataclass(frozen=True)
class GridPoint:
    batch_size: int
    learning_rate: float

    @property
    def tag(self) -> str:
        return f"bs{self.batch_size}_lr{self.learning_rate:g}"


@dataclass(frozen=True)
class KeptState:
    """The state one selection rule keeps: the best validation score seen so far.

    Attributes:
        step, epoch: when it was reached. val_loss, val_tpr: on that evaluation's sample.
        state: the network's weights. weights: the loss weights' (their log-variances).
    """

    step: int
    epoch: float
    val_loss: float
    val_tpr: float
    state: dict
    weights: dict


@dataclass(frozen=True)
class TrainResult:
    """What one training run gives: the selected state (best validation score under
    ``training.selection``), its validation loss on the sample, the curves, the loss weights
    of that state, and what each rule of :data:`SELECTION_RULES` kept in the same run (the
    configured rule's is the selected state; early stopping follows the configured rule)."""

    point: GridPoint
    best_state: dict
    best_val_loss: float
    history: list[dict]
    alphas: np.ndarray
    kept: dict[str, KeptState]
    seconds: dict[str, float] = dataclasses.field(default_factory=dict)


def model_config(training: TrainingConfig) -> ModelConfig:
    return ModelConfig(training.embedding, training.hidden, training.choice_embedding, training.mlp, training.with_state, training.features)


def build_model(config: StudyConfig, head_sizes: tuple[int, ...], pool: PoolTensors, architecture: str = "concat") -> PreferenceNet:
    n_facts = 0 if pool.states is None else pool.states.shape[2]
    return ARCHITECTURES[architecture](model_config(config.training), config.dataset.queries, head_sizes, n_facts)


SELECTION_RULES = ("loss", "tpr")
CHECKPOINT_FORMAT = 2  # 2: every rule's kept state (a format-1 checkpoint is not resumed)
# the sources whose code decides what a run learns (the network, the loss, the loop); a change in
# any of them makes a checkpoint another run's. training_stage.py only feeds and reads runs: its
# data enter the key through the fingerprints
TRAINING_SOURCES: tuple[Path, ...] = (Path(__file__).with_name("model.py"), Path(__file__).with_name("examples.py"), Path(__file__))


def training_code_hash() -> str:
    """SHA-256 over :data:`TRAINING_SOURCES`' names and contents, and torch's version."""
    digest = hashlib.sha256(torch.__version__.encode())
    for path in TRAINING_SOURCES:
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def pool_fingerprint(pool: PoolTensors) -> str:
    """SHA-256 of the pool's token arrays (the ids in the examples point into them)."""
    digest = hashlib.sha256()
    for tensor in (pool.actions, pool.args, pool.states, pool.lengths):
        if tensor is not None:
            digest.update(np.ascontiguousarray(tensor.cpu().numpy()).tobytes())
    return digest.hexdigest()


def bf16_supported(device: str) -> bool:
    """Whether ``device`` has native bfloat16 arithmetic (on the CPU: oneDNN's check for
    AVX512-BF16 or AMX; elsewhere bf16 is emulated, tens of times slower than fp32)."""
    if device == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a build without oneDNN
        return False


def check_precision(training: TrainingConfig) -> None:
    """Refuse ``training.precision: bf16`` on a machine without native bf16, before any training.

    Raises:
        ConfigError: one line naming the key and the fix.
    """
    if training.precision == "bf16" and not bf16_supported(training.device):
        what = "GPU" if training.device == "cuda" else f"CPU ({torch.backends.cpu.get_cpu_capability()}, no AVX512-BF16 or AMX)"
        raise ConfigError(f"key 'training.precision': bf16 needs native bfloat16 and this {what} has none; "
                          "set training.precision: fp32 (or train on a machine with it)")


def inference_forward(model: PreferenceNet, examples: int, trajectories: int) -> Callable:
    """The cheaper of the paper architecture's two equal per-example forwards for a chunk of
    ``examples``: the slots (first layer once per slot and distinct trajectory) once the chunk
    has at least 4 examples per trajectory of the pool, else :meth:`PreferenceNet.forward`.
    Subclasses (``set``, ``compositional``) have their own trunk: always their forward."""
    if type(model) is PreferenceNet and examples >= 4 * trajectories:
        return model.forward_slots
    return model.forward


def validation_metrics(model: PreferenceNet, pool: PoolTensors, data: Examples, index: np.ndarray, device: str,
                       batch: int = 2048) -> dict[str, float]:
    """On ``data[index]``, from one forward pass (no gradients): ``loss``, the unweighted sum
    over heads of the mean KL loss, and ``tpr``, the fraction whose every head is right (users
    at the model's beta_train)."""
    total, hits = 0.0, 0
    with torch.no_grad():
        for start in range(0, len(index), batch):
            part = index[start : start + batch]
            q, c, t = data.batch(part, device)
            logits = inference_forward(model, len(part), len(pool.lengths))(pool, q, c)
            total += float(head_losses(logits, t).sum()) * len(part)
            predicted = torch.stack([z.argmax(dim=1) for z in logits], dim=1).cpu().numpy()
            hits += int((predicted == np.asarray(data.values[part])).all(axis=1).sum())
    return {"loss": total / max(len(index), 1), "tpr": hits / max(len(index), 1)}


def selection_score(metrics: dict[str, float], rule: str) -> float:
    """What ``training.selection: rule`` minimises: the loss, or -TPR."""
    return metrics["loss"] if rule == "loss" else -metrics["tpr"]


def predict(model: PreferenceNet, pool: PoolTensors, queries: np.ndarray, choices: np.ndarray, device: str, batch: int = 4096) -> np.ndarray:
    """Per-head argmax values. Shapes (M, L, 2), (M, L) -> (M, N)."""
    out = []
    with torch.no_grad():
        for start in range(0, len(choices), batch):
            q = torch.as_tensor(np.asarray(queries[start : start + batch], dtype=np.int64), device=device)
            c = torch.as_tensor(np.asarray(choices[start : start + batch], dtype=np.int64), device=device)
            logits = inference_forward(model, len(c), len(pool.lengths))(pool, q, c)
            out.append(torch.stack([z.argmax(dim=1) for z in logits], dim=1).cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 0), np.int64)


def predict_posterior(model: PreferenceNet, pool: PoolTensors, queries: np.ndarray, choices: np.ndarray, device: str,
                      batch: int = 4096) -> np.ndarray:
    """The posterior over all of P of a ``compositional`` model. Shapes (M, L, 2), (M, L) -> (M, |P|)."""
    out = []
    with torch.no_grad():
        for start in range(0, len(choices), batch):
            q = torch.as_tensor(np.asarray(queries[start : start + batch], dtype=np.int64), device=device)
            c = torch.as_tensor(np.asarray(choices[start : start + batch], dtype=np.int64), device=device)
            out.append(model.posterior(pool, q, c).double().cpu().numpy())
    return np.concatenate(out)


def _save(path: Path, state: dict) -> None:
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_checkpoint(path: Path) -> dict:
    """Load a checkpoint; a damaged one is an error, never silently replaced.

    Raises:
        ArtifactError: naming the file and the fix.
    """
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises several types for a damaged file
        raise ArtifactError(f"{path}: checkpoint is damaged ({type(error).__name__}); delete it to train this run from the start") from None


@dataclass
class TrainingProgress:
    """How far a run has come: what its checkpoint keeps besides the tensors' states (plain
    values and dicts, so that a checkpoint pickles no class of this module).

    Attributes:
        step: optimiser steps taken.
        kept: per rule of :data:`SELECTION_RULES`, the best evaluation so far (the fields of
            :class:`KeptState`).
        evaluations_without_gain: evaluations in a row that did not beat ``kept`` under
            ``training.selection`` (early stopping's counter).
        history: one record per evaluation: step, epoch, train_loss, val_loss, val_tpr.
        perm: this epoch's permutation of the batch units.
        done: early stopping or the step limit reached.
        loss_since_evaluation: the sum of the training losses since the last evaluation.
        seconds: wall seconds per phase of :data:`PHASES`, over every session of this run.
    """

    step: int = 0
    kept: dict[str, dict] = dataclasses.field(default_factory=dict)
    evaluations_without_gain: int = 0
    history: list[dict] = dataclasses.field(default_factory=list)
    perm: np.ndarray | None = None
    done: bool = False
    loss_since_evaluation: float = 0.0
    seconds: dict[str, float] = dataclasses.field(default_factory=dict)

    @contextmanager
    def timed(self, phase: str):
        """Add the block's wall seconds to ``seconds[phase]``."""
        started = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] = self.seconds.get(phase, 0.0) + time.perf_counter() - started


@dataclass
class _Run:
    """One run's moving parts: the network, its loss weights, the optimiser, the training and
    validation generators, and its progress."""

    model: PreferenceNet
    weights: UncertaintyWeights
    optimizer: torch.optim.Optimizer
    rng: np.random.Generator
    val_rng: np.random.Generator
    progress: TrainingProgress

    def checkpoint(self, key: str) -> dict:
        return {"key": key, "model": self.model.state_dict(), "weights": self.weights.state_dict(), "optimizer": self.optimizer.state_dict(),
                "rng": self.rng.bit_generator.state, "val_rng": self.val_rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(), "state": vars(self.progress)}

    def restore(self, saved: dict) -> None:
        self.model.load_state_dict(saved["model"])
        self.weights.load_state_dict(saved["weights"])
        self.optimizer.load_state_dict(saved["optimizer"])
        self.rng.bit_generator.state = saved["rng"]
        self.val_rng.bit_generator.state = saved["val_rng"]
        torch.set_rng_state(saved["torch_rng"])
        self.progress = TrainingProgress(**saved["state"])


@dataclass(frozen=True)
class _Schedule:
    """When a run evaluates and stops, in optimiser steps, and how many validation examples each
    evaluation samples."""

    plan: BatchPlan
    eval_interval: int
    max_steps: int
    val_sample: int

    @classmethod
    def of(cls, t: TrainingConfig, train: Examples, val: Examples, point: GridPoint, architecture: str) -> _Schedule:
        plan = BatchPlan(train, point.batch_size, t.sampling)
        epoch = plan.steps_per_epoch
        return cls(plan, max(1, round(t.eval_every * epoch)), max(1, round(t.max_epochs_by_architecture.get(architecture, t.max_epochs) * epoch)),
                   max(1, round(t.val_sample * len(val))))

    def evaluates_at(self, step: int) -> bool:
        return step % self.eval_interval == 0 or step >= self.max_steps


def _new_run(config: StudyConfig, point: GridPoint, pool: PoolTensors, head_sizes: tuple[int, ...], seed: int, architecture: str) -> _Run:
    t = config.training
    torch.manual_seed(seed)
    model = build_model(config, head_sizes, pool, architecture).to(t.device)
    weights = UncertaintyWeights(len(head_sizes)).to(t.device)
    # weight decay would pull the log-variances to 0 (alpha = 1): it applies to the network only
    optimizer = torch.optim.AdamW([{"params": list(model.parameters()), "weight_decay": t.weight_decay},
                                   {"params": list(weights.parameters()), "weight_decay": 0.0}], lr=point.learning_rate)
    return _Run(model, weights, optimizer, streams.rng(seed, "training_batches"), streams.rng(seed, "validation_samples"), TrainingProgress())


def checkpoint_key(config: StudyConfig, point: GridPoint, pool: PoolTensors, train: Examples, val: Examples,
                   head_sizes: tuple[int, ...], seed: int, architecture: str) -> str:
    """What a checkpoint must carry to be resumed: the same code, training config, grid point,
    seed and data. Scheduling keys and the grid's other points (this run is ``point``) do not
    change a run."""
    identity = {k: v for k, v in dataclasses.asdict(config.training).items() if k not in CHECKPOINT_NOT_KEYS}
    return json.dumps([identity, dataclasses.asdict(point), seed, train.fingerprint(), val.fingerprint(), pool_fingerprint(pool),
                       training_code_hash(), list(head_sizes), architecture, CHECKPOINT_FORMAT], sort_keys=True)


def _resume(run: _Run, checkpoint: Path, key: str) -> None:
    saved = load_checkpoint(checkpoint) if checkpoint.exists() else None
    if saved is None:
        return
    if saved.get("key") != key:
        print(f"{checkpoint.name}: written by another run (code, data or settings differ): training from the start")
        return
    run.restore(saved)
    print(f"{checkpoint.name}: resumed at step {run.progress.step} ({len(run.progress.history)} evaluations done)")


# where a run's wall time goes: drawing and copying batches, optimiser steps (forward, backward,
# update), validation, checkpoint writes
PHASES = ("data", "steps", "validation", "checkpoints")


def _next_batch(run: _Run, plan: BatchPlan, train: Examples, device: str) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
    progress = run.progress
    position = progress.step % plan.steps_per_epoch
    if position == 0 or progress.perm is None:
        progress.perm = run.rng.permutation(plan.units)
    return train.batch(plan.batch(progress.perm, position), device)


def _train_step(run: _Run, batch: tuple, pool: PoolTensors, forward: Callable, t: TrainingConfig) -> None:
    progress = run.progress
    q, c, targets = batch
    run.model.train()
    # bf16: the forward's matmuls and LSTM in bfloat16; the losses from fp32 logits
    with torch.autocast(device_type=t.device, dtype=torch.bfloat16, enabled=t.precision == "bf16"):
        logits = forward(pool, q, c)
    loss = run.weights(head_losses([z.float() for z in logits], targets))
    run.optimizer.zero_grad()
    loss.backward()
    run.optimizer.step()
    progress.step += 1
    progress.loss_since_evaluation += float(loss.detach())


def _keep_best(run: _Run, metrics: dict[str, float], epoch: float, selection: str) -> None:
    """Each rule keeps its best state (so that notebook 05 can show what each picks); the
    configured rule's counts the evaluations without gain."""
    progress = run.progress
    for rule in SELECTION_RULES:
        kept = progress.kept.get(rule)
        if kept is None or selection_score(metrics, rule) < selection_score({"loss": kept["val_loss"], "tpr": kept["val_tpr"]}, rule):
            progress.kept[rule] = {"step": progress.step, "epoch": epoch, "val_loss": metrics["loss"], "val_tpr": metrics["tpr"],
                                   "state": copy.deepcopy(run.model.state_dict()), "weights": copy.deepcopy(run.weights.state_dict())}
            if rule == selection:
                progress.evaluations_without_gain = 0
        elif rule == selection:
            progress.evaluations_without_gain += 1


def _evaluate(run: _Run, schedule: _Schedule, pool: PoolTensors, val: Examples, t: TrainingConfig) -> dict:
    """Validate on a fresh sample, keep the best states, record the evaluation and decide
    whether the run is done; returns the record."""
    progress = run.progress
    run.model.eval()
    sample = np.sort(run.val_rng.choice(len(val), size=schedule.val_sample, replace=False))
    metrics = validation_metrics(run.model, pool, val, sample, t.device)
    epoch = progress.step / schedule.plan.steps_per_epoch
    _keep_best(run, metrics, epoch, t.selection)
    # the mean over the steps since the previous evaluation: the last one may be fewer than eval_interval
    since = progress.step - (progress.history[-1]["step"] if progress.history else 0)
    record = {"step": progress.step, "epoch": epoch, "train_loss": progress.loss_since_evaluation / since,
              "val_loss": metrics["loss"], "val_tpr": metrics["tpr"]}
    progress.history.append(record)
    progress.loss_since_evaluation = 0.0
    progress.done = progress.evaluations_without_gain >= t.patience or progress.step >= schedule.max_steps
    return record


def train_one(
    config: StudyConfig,
    point: GridPoint,
    pool: PoolTensors,
    train: Examples,
    val: Examples,
    head_sizes: tuple[int, ...],
    checkpoint: Path,
    seed: int,
    on_evaluation: Callable[[dict], None] | None = None,
    architecture: str = "concat",
) -> TrainResult:
    """Train one grid point with early stopping, resuming from ``checkpoint`` if it exists.

    Early stopping and the kept state follow ``training.selection``: the validation loss (the
    paper's) or the validation TPR. The loss weights returned are those of the kept state.
    """
    t = config.training
    check_precision(t)
    torch.set_num_threads(t.threads)
    # deterministic kernels on the CPU; on CUDA, enforcing them makes cuBLAS/cuDNN LSTMs raise
    torch.use_deterministic_algorithms(t.device == "cpu")
    run = _new_run(config, point, pool, head_sizes, seed, architecture)
    key = checkpoint_key(config, point, pool, train, val, head_sizes, seed, architecture)
    _resume(run, checkpoint, key)
    schedule = _Schedule.of(t, train, val, point, architecture)
    forward = training_forward(run.model, t, point, architecture, len(pool.lengths))
    pool = PoolTensors(*(x.to(t.device) if x is not None else None for x in (pool.actions, pool.args, pool.states, pool.lengths)))
    saved_at = time.monotonic()
    while not run.progress.done:
        progress = run.progress
        with progress.timed("data"):
            batch = _next_batch(run, schedule.plan, train, t.device)
        with progress.timed("steps"):
            _train_step(run, batch, pool, forward, t)
        if schedule.evaluates_at(progress.step):
            with progress.timed("validation"):
                record = _evaluate(run, schedule, pool, val, t)
            if progress.done or time.monotonic() - saved_at >= t.checkpoint_every_s:
                with progress.timed("checkpoints"):
                    _save(checkpoint, run.checkpoint(key))
                saved_at = time.monotonic()
            if on_evaluation is not None:
                on_evaluation(record)
    kept = {rule: KeptState(**values) for rule, values in run.progress.kept.items()}
    run.weights.load_state_dict(kept[t.selection].weights)
    return TrainResult(point, kept[t.selection].state, kept[t.selection].val_loss, run.progress.history, run.weights.alphas, kept,
                       dict(run.progress.seconds))


def training_forward(model: PreferenceNet, t: TrainingConfig, point: GridPoint, architecture: str, trajectories: int) -> Callable:
    """The cheapest of the paper architecture's equal forwards for these batches: its first
    layer once per sequence for whole-sequence batches, once per (slot, distinct trajectory)
    when a batch has at least 4 examples per trajectory of the pool; else the plain forward.
    (One step at the paper's sizes on the default pool, 206 trajectories, one thread: the slots
    0.80x the plain forward at batch 256, 0.89x at 512, 1.58x at 1024, 3.6x at 4096.)"""
    if architecture != "concat":
        return model.forward
    if t.sampling == "sequences":
        return model.forward_shared
    return inference_forward(model, point.batch_size, trajectories)


def grid(training: TrainingConfig) -> list[GridPoint]:
    return [GridPoint(b, lr) for b in training.batch_sizes for lr in training.learning_rates]
