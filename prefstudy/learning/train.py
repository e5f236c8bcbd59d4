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
prints ``resumed at step N``. ``training.precision: bf16`` runs the forward pass under bfloat16
autocast; weights, optimizer state, losses and validation stay fp32. On CUDA, LSTM kernels are not bit-deterministic, so a resumed GPU run
matches an uninterrupted one only up to floating-point noise.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..core.artifacts import atomic_write_bytes
from ..core.config import SCHEDULING_KEYS, StudyConfig, TrainingConfig
from ..core.errors import ArtifactError, ConfigError
from .model import ARCHITECTURES, ModelConfig, PoolTensors, PreferenceNet, UncertaintyWeights, head_losses


@dataclass(frozen=True)
class Examples:
    """Inputs and targets of one split.

    Attributes:
        queries: shape (M, L, 2) trajectory ids. choices: shape (M, L).
        targets: N arrays, array n of shape (M, |P^n|) (one-hot or a PMF).
        values: shape (M, N), the true sub-preference values (for selection by TPR).
        sequence: shape (M,), each example's sequence; derived from ``queries``, so not part
            of the fingerprint.
    """

    queries: np.ndarray
    choices: np.ndarray
    targets: list[np.ndarray]
    values: np.ndarray
    sequence: np.ndarray | None = None  # shape (M,), each example's query sequence (for sampling by sequence)

    def __len__(self) -> int:
        return len(self.choices)

    def fingerprint(self) -> str:
        """SHA-256 of every input and target (a checkpoint resumes only on the same data)."""
        digest = hashlib.sha256()
        for array in (self.queries, self.choices, *self.targets, self.values):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()

    def batch(self, index: np.ndarray, device: str) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        q = torch.as_tensor(np.asarray(self.queries[index], dtype=np.int64), device=device)
        c = torch.as_tensor(np.asarray(self.choices[index], dtype=np.int64), device=device)
        t = [torch.as_tensor(np.asarray(h[index], dtype=np.float32), device=device) for h in self.targets]
        return q, c, t


class BatchPlan:
    """Which examples make each training batch (``training.sampling``).

    ``examples``: a permutation of the examples, cut into batches (independent draws).
    ``sequences``: a permutation of the query sequences; each batch holds every example of
    ``batch_size // group`` whole sequences (group: examples per sequence, all the split's
    preferences answering it at beta_train). An epoch still visits every example once and the
    expected gradient is the same, but the examples of a batch share their queries, so its
    gradient varies more than one of independent draws — and the paper architecture's first
    layer can be computed once per sequence (:meth:`PreferenceNet.forward_shared`).
    """

    def __init__(self, data: Examples, batch_size: int, sampling: str) -> None:
        self.sampling = sampling
        if sampling == "sequences":
            if data.sequence is None:
                raise ValueError("sampling by sequences needs each example's sequence")
            order = np.argsort(np.asarray(data.sequence), kind="stable")
            _, starts, counts = np.unique(np.asarray(data.sequence)[order], return_index=True, return_counts=True)
            self.order, self.starts, self.counts = order, starts, counts
            self.per_batch = max(1, batch_size // int(counts.max()))
            self.units = len(starts)
        else:
            self.per_batch, self.units = batch_size, len(data)

    @property
    def steps_per_epoch(self) -> int:
        return math.ceil(self.units / self.per_batch)

    def batch(self, perm: np.ndarray, position: int) -> np.ndarray:
        """The example ids of batch ``position`` of an epoch whose units are permuted by ``perm``."""
        units = perm[position * self.per_batch : (position + 1) * self.per_batch]
        if self.sampling != "sequences":
            return units
        return np.concatenate([self.order[self.starts[u] : self.starts[u] + self.counts[u]] for u in units])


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
TRAINING_SOURCES: tuple[Path, ...] = (Path(__file__).with_name("model.py"), Path(__file__))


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
            logits = model(pool, q, c)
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
            out.append(torch.stack([z.argmax(dim=1) for z in model(pool, q, c)], dim=1).cpu().numpy())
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
    device = t.device
    torch.set_num_threads(t.threads)
    # deterministic kernels on the CPU; on CUDA, enforcing them makes cuBLAS/cuDNN LSTMs raise
    torch.use_deterministic_algorithms(device == "cpu")
    torch.manual_seed(seed)
    model = build_model(config, head_sizes, pool, architecture).to(device)
    weights = UncertaintyWeights(len(head_sizes)).to(device)
    # weight decay would pull the log-variances to 0 (alpha = 1): it applies to the network only
    optimizer = torch.optim.AdamW([{"params": list(model.parameters()), "weight_decay": t.weight_decay},
                                   {"params": list(weights.parameters()), "weight_decay": 0.0}], lr=point.learning_rate)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 6, 0]))
    val_rng = np.random.default_rng(np.random.SeedSequence([seed, 6, 1]))
    plan = BatchPlan(train, point.batch_size, t.sampling)
    steps_per_epoch = plan.steps_per_epoch
    forward = model.forward_shared if t.sampling == "sequences" and architecture == "concat" else model.forward
    eval_interval = max(1, round(t.eval_every * steps_per_epoch))
    max_steps = max(1, round(t.max_epochs_by_architecture.get(architecture, t.max_epochs) * steps_per_epoch))
    sample = max(1, round(t.val_sample * len(val)))
    state = {"step": 0, "kept": {}, "bad": 0, "history": [], "perm": None, "done": False, "running": 0.0}
    # a checkpoint resumes only the run that wrote it: same code, training config, grid point, seed and
    # data; scheduling keys and the grid's other points (this one is ``point``) do not change this run
    identity = {k: v for k, v in dataclasses.asdict(t).items() if k not in (*SCHEDULING_KEYS, "batch_sizes", "learning_rates")}
    key = json.dumps([identity, dataclasses.asdict(point), seed, train.fingerprint(), val.fingerprint(), pool_fingerprint(pool),
                      training_code_hash(), list(head_sizes), architecture, CHECKPOINT_FORMAT], sort_keys=True)
    saved = load_checkpoint(checkpoint) if checkpoint.exists() else None
    if saved is not None and saved.get("key") != key:
        print(f"{checkpoint.name}: written by another run (code, data or settings differ): training from the start")
    if saved is not None and saved.get("key") == key:
        model.load_state_dict(saved["model"])
        weights.load_state_dict(saved["weights"])
        optimizer.load_state_dict(saved["optimizer"])
        rng.bit_generator.state = saved["rng"]
        val_rng.bit_generator.state = saved["val_rng"]
        torch.set_rng_state(saved["torch_rng"])
        state = saved["state"]
        print(f"{checkpoint.name}: resumed at step {state['step']} ({len(state['history'])} evaluations done)")
    pool = PoolTensors(*(x.to(device) if x is not None else None for x in (pool.actions, pool.args, pool.states, pool.lengths)))
    while not state["done"]:
        position = state["step"] % steps_per_epoch
        if position == 0 or state["perm"] is None:
            state["perm"] = rng.permutation(plan.units)
        index = plan.batch(state["perm"], position)
        q, c, targets = train.batch(index, device)
        model.train()
        # bf16: the forward's matmuls and LSTM in bfloat16; the losses from fp32 logits
        with torch.autocast(device_type=device, dtype=torch.bfloat16, enabled=t.precision == "bf16"):
            logits = forward(pool, q, c)
        loss = weights(head_losses([z.float() for z in logits], targets))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        state["step"] += 1
        state["running"] += float(loss.detach())
        if state["step"] % eval_interval == 0 or state["step"] >= max_steps:
            model.eval()
            metrics = validation_metrics(model, pool, val, np.sort(val_rng.choice(len(val), size=sample, replace=False)), device)
            epoch = state["step"] / steps_per_epoch
            # both rules keep their best state, so that notebook 05 can show what each picks; plain
            # dicts in the checkpoint (a pickled class would tie it to this module's path)
            for rule in SELECTION_RULES:
                kept = state["kept"].get(rule)
                if kept is None or selection_score(metrics, rule) < selection_score({"loss": kept["val_loss"], "tpr": kept["val_tpr"]}, rule):
                    state["kept"][rule] = {"step": state["step"], "epoch": epoch, "val_loss": metrics["loss"], "val_tpr": metrics["tpr"],
                                           "state": copy.deepcopy(model.state_dict()), "weights": copy.deepcopy(weights.state_dict())}
                    if rule == t.selection:
                        state["bad"] = 0
                elif rule == t.selection:
                    state["bad"] += 1
            # the mean over the steps since the previous evaluation: the last one may be fewer than eval_interval
            since = state["step"] - (state["history"][-1]["step"] if state["history"] else 0)
            record = {"step": state["step"], "epoch": epoch, "train_loss": state["running"] / since,
                      "val_loss": metrics["loss"], "val_tpr": metrics["tpr"]}
            state["history"].append(record)
            state["running"] = 0.0
            state["done"] = state["bad"] >= t.patience or state["step"] >= max_steps
            _save(checkpoint, {"key": key, "model": model.state_dict(), "weights": weights.state_dict(), "optimizer": optimizer.state_dict(),
                               "rng": rng.bit_generator.state, "val_rng": val_rng.bit_generator.state,
                               "torch_rng": torch.get_rng_state(), "state": state})
            if on_evaluation is not None:
                on_evaluation(record)
    kept = {rule: KeptState(**values) for rule, values in state["kept"].items()}
    weights.load_state_dict(kept[t.selection].weights)
    return TrainResult(point, kept[t.selection].state, kept[t.selection].val_loss, state["history"], weights.alphas, kept)


def grid(training: TrainingConfig) -> list[GridPoint]:
    return [GridPoint(b, lr) for b in training.batch_sizes for lr in training.learning_rates]
