"""Study configuration: YAML files loaded into typed, frozen dataclasses.

Every key is checked: an unknown key, a wrong type or an out-of-range value raises
:class:`~prefstudy.core.errors.ConfigError` with one line naming the file, the key and what is
allowed.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError

# What the config names of the kitchen, as plain data (the ground floor imports nothing of the
# package; tests/test_config.py checks that these are prefstudy.planning's own).
FEATURE_NAMES = ("receptacles_open", "receptacles_operated", "fruit_before_bowl")  # planning.features.FEATURES
RECEPTACLE_NAMES = ("fridge_push_point", "cab_push_point_4", "cab_push_point_5", "cab_push_point_6",
                    "cab_push_point_7")  # planning.kitchen.RECEPTACLES


def _range(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, choices: tuple = ()) -> dict:
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices}


@dataclass(frozen=True)
class EpisodesConfig:
    """Problem instances: ``count`` random sets of initially open receptacles drawn with
    ``seed`` (episode 0 is always Habitat's own, every receptacle closed), or an explicit list
    (``initially_open``, one list of receptacle names per episode)."""

    count: int = field(default=4, metadata=_range(1, 32))
    seed: int = field(default=0, metadata=_range(0))
    initially_open: tuple[tuple[str, ...], ...] | None = None


@dataclass(frozen=True)
class SubPreferenceConfig:
    """One sub-preference: the ``feature`` of a plan it weighs (one of :data:`FEATURE_NAMES`) and
    the weight of each of its ``values`` (its head's classes, in this order)."""

    feature: str = field(metadata=_range(choices=FEATURE_NAMES))
    values: dict[str, float] = field(default_factory=dict)


def _default_preferences() -> dict[str, SubPreferenceConfig]:
    return {
        "receptacle_final_state": SubPreferenceConfig(
            "receptacles_open", {"closed": 1.0, "open": -1.0, "no_preference": 0.0}
        ),
        "receptacles_operated": SubPreferenceConfig(
            "receptacles_operated", {"fewer": 1.0, "more": -1.0, "no_preference": 0.0}
        ),
        "subtask_order": SubPreferenceConfig(
            "fruit_before_bowl", {"bowl_first": 1.0, "fruit_first": -1.0, "no_preference": 0.0}
        ),
    }


@dataclass(frozen=True)
class PlannerConfig:
    """The planner and how its problems are weighted.

    ``name``: the planner (``symk``, SymK's top-k symbolic search: the only one installed here;
    the paper used OPTIC). ``top_k``: plans asked per problem (stage 02's pool takes the k
    cheapest of each compiled preference problem; a problem may have fewer). ``timeout_s``: the
    wall-clock limit of one SymK run: stage 02 refuses a problem that reaches it (the pool would
    miss plans); notebook 08's closed loop records a timed-out problem as timed out and scores the
    pool's argmin for it instead (so, on a machine busy enough to reach it, 08's SymK check depends
    on the load; raise it, or keep ``closed_loop.symk_sample`` small). ``workers``: planner
    processes at once (also the plan checker's).
    ``preference_weight`` converts one unit of preference cost into metres of travel; it is
    large enough that plans are ordered by preference cost first, then by distance.
    ``cost_scale`` is the planner's integer cost units per metre. Symbolic search walks the
    cost layers one by one, so larger scales cost planning time.
    """

    name: str = field(default="symk", metadata=_range(choices=("symk",)))
    top_k: int = field(default=4, metadata=_range(1, 1000))
    timeout_s: float = field(default=60.0, metadata=_range(0, lo_open=True))
    workers: int = field(default=2, metadata=_range(1, 64))
    preference_weight: float = field(default=20.0, metadata=_range(0, lo_open=True))
    cost_scale: int = field(default=2, metadata=_range(1, 100))


@dataclass(frozen=True)
class UsersConfig:
    """Simulated users (:mod:`prefstudy.data.users`).

    ``betas``: the noisy-rational levels (the paper's 10, 1, 0.5; the noise-free user is always
    simulated too); every table and figure orders and labels the study's own levels (∅, then from
    the largest β down), and ``training.models`` names them (``single_20``). ``tau``: the indifference margin in cost units (a noise-free user says "no
    preference" when costs differ by at most tau). ``kappa``: the scale of the costs noisy users
    see — the paper does not state it; ``fit`` (the default) fits it by least squares to the
    paper's PR column (``prefstudy/data/reference/paper_pr_column.csv``) in stage 03, a number fixes
    it (``1.0`` is the data before calibration existed). ``choice_model``: ``three_outcome``
    (ours, with "no preference") or ``boltzmann_two`` (the paper's literal two-option model).
    """

    betas: tuple[float, ...] = (10.0, 1.0, 0.5)
    tau: float = field(default=0.1, metadata=_range(0))
    kappa: float | str = "fit"
    choice_model: str = field(default="three_outcome", metadata=_range(choices=("three_outcome", "boltzmann_two")))


HEADLINE_SPLIT = "pairs_and_preferences"  # the paper's split: neither pairs nor preferences repeat across splits


@dataclass(frozen=True)
class DatasetConfig:
    """The dataset D: about ``examples`` examples (M) of ``queries`` queries (L) each.

    ``split``: ``pairs_and_preferences`` (the paper: neither trajectory pairs nor user
    preferences repeat across train/val/test), ``pairs`` (every preference in every split) or
    ``examples`` (a diagnosis, not the paper's split: the examples of one grid of sequences and
    preferences assigned to the splits at random, so that sequences, and examples, recur).
    ``fractions``: the train, validation and test shares of what the split divides (pairs,
    preferences or examples), in that order, summing to 1. ``replicates``: noisy replicates per
    (sequence, preference).
    """

    examples: int = field(default=30_000, metadata=_range(3, 100_000_000))
    queries: int = field(default=10, metadata=_range(1, 30))
    split: str = field(default=HEADLINE_SPLIT, metadata=_range(choices=(HEADLINE_SPLIT, "pairs", "examples")))
    fractions: tuple[float, ...] = (0.6, 0.2, 0.2)
    replicates: int = field(default=1, metadata=_range(1, 100))


# The paper's noise levels as labels (its Table I): the default models'. A study's own are its
# users.betas', and every table and figure takes them from its data.
PAPER_LEVELS = ("none", "10", "1", "0.5")
# The identity rules: which keys decide a stage, a checkpoint and a study.
# A stage's: every key of the sections it reads, but the training keys that schedule work and do
# not change what a model learns.
SCHEDULING_KEYS = ("models", "parallel", "checkpoint_every_s")
# A checkpoint's: the training section, less those and the grid (a run is one point of it).
CHECKPOINT_NOT_KEYS = (*SCHEDULING_KEYS, "batch_sizes", "learning_rates")
# A study's, which its participants' sessions belong to: what defines its data (the kitchen and
# its episodes, the preferences, the planner's pool, the users' model and the split, which decides
# the test pairs a page asks); not the training section, nor the planner's worker count.
STUDY_SECTIONS = ("seed", "episodes", "preferences", "planner", "users", "dataset")
NOT_STUDY_KEYS = {"planner": ("workers",)}
ARCHITECTURES = ("concat", "set", "compositional")
SUPERVISIONS = ("single", "distribution", "noisy_distribution", "posterior")
PAPER_MODELS = (
    *(f"single_{b}" for b in PAPER_LEVELS),
    *(f"distribution_{b}" for b in PAPER_LEVELS),
    *(f"noisy_distribution_{b}" for b in PAPER_LEVELS[1:]),
)


@dataclass(frozen=True)
class TrainingConfig:
    """Model architecture, the grid search and early stopping (paper Sec. IV-B, IV-C).

    ``models``: which to train, named ``[<architecture>_]<supervision>_<beta_train>`` with
    architecture ``concat`` (the paper's), ``set`` (order-invariant) or ``compositional`` (a
    posterior over P from learned features, see :mod:`prefstudy.learning.model`; ``features`` is its d)
    — a name without one takes ``architecture`` — and supervision
    ``single`` (cross-entropy to V), ``distribution`` (KL to the noise-free PMF),
    ``noisy_distribution`` (KL to the PMF of the noisy sequences) or ``posterior`` (KL to the
    exact posterior's marginals, an option), and beta_train ``none``, ``10``, ``1``, ``0.5``
    (any beta of ``users.betas``). ``sampling``: batches of independent ``examples`` (the
    paper's) or of whole query ``sequences`` (every example of each drawn sequence; see
    :class:`prefstudy.learning.examples.BatchPlan`). Early stopping: ``patience`` successive evaluations without
    a better validation score, one evaluation every ``eval_every`` of an epoch on a random
    ``val_sample`` of the validation split; ``selection`` is that score and picks the grid
    point: ``loss`` (the paper's) or ``tpr`` (validation TPR with users at the model's
    beta_train). ``seed``: the training runs' seed (initialisation, batch order, validation
    samples) where it should differ from the study's ``seed`` (a seed study: the same data,
    trained again); null takes the study's. Sizes (paper Sec. IV-B: 64, 128, 16, 512):
    ``embedding``, the per-step embedding of a trajectory's actions and objects; ``hidden``, the
    LSTM's hidden size over a trajectory's steps; ``choice_embedding``, the embedding of a
    query's answer (A, B, no preference); ``mlp``, the width of the layers over the L queries'
    concatenation. ``with_state``: whether each step's symbolic state (its true facts, one-hot)
    joins the step's embedding (not in the paper). The grid search (paper Sec. IV-C): every
    (``batch_sizes``, ``learning_rates``) pair is trained and the one with the best validation
    score is kept (per model). ``weight_decay``: AdamW's, on the network's weights (the loss
    weights have none). ``max_epochs``: the most epochs a run trains (fractions allowed) when
    patience does not stop it first; ``max_epochs_by_architecture`` overrides it per architecture
    (``{compositional: 40}``). ``parallel`` models train at once, each on
    ``threads`` CPU threads, on ``device`` ``cpu`` or ``cuda``. ``precision``: ``fp32``, or ``bf16``:
    the forward pass under bfloat16 autocast, with fp32 master weights, optimizer state,
    losses and validation (it changes the model, so it is part of a stage's and a checkpoint's
    identity); bf16 needs native support (AVX512-BF16 or AMX on the CPU, a bf16 GPU), and a
    machine without it refuses the config before training starts. The same seed, precision
    and machine type give the same bytes in both. ``checkpoint_every_s``: 0 writes a run's
    checkpoint at every evaluation; more writes it at the first evaluation that long after the
    last one (a resumed run ends the same, having redone more steps).
    """

    models: tuple[str, ...] = PAPER_MODELS
    architecture: str = field(default="concat", metadata=_range(choices=ARCHITECTURES))
    features: int = field(default=8, metadata=_range(1, 4096))
    selection: str = field(default="loss", metadata=_range(choices=("loss", "tpr")))
    sampling: str = field(default="examples", metadata=_range(choices=("examples", "sequences")))
    embedding: int = field(default=16, metadata=_range(1, 4096))
    hidden: int = field(default=32, metadata=_range(1, 4096))
    choice_embedding: int = field(default=8, metadata=_range(1, 4096))
    mlp: int = field(default=64, metadata=_range(1, 65536))
    with_state: bool = False
    batch_sizes: tuple[int, ...] = (128,)
    learning_rates: tuple[float, ...] = (3e-3,)
    weight_decay: float = field(default=0.01, metadata=_range(0))
    max_epochs: float = field(default=10.0, metadata=_range(0, lo_open=True))
    max_epochs_by_architecture: dict[str, float] = field(default_factory=dict)
    patience: int = field(default=60, metadata=_range(1))
    eval_every: float = field(default=0.05, metadata=_range(0, 1, lo_open=True))
    val_sample: float = field(default=0.05, metadata=_range(0, 1, lo_open=True))
    seed: int | None = field(default=None, metadata=_range(0))
    threads: int = field(default=1, metadata=_range(1, 64))
    parallel: int = field(default=2, metadata=_range(1, 64))
    device: str = field(default="cpu", metadata=_range(choices=("cpu", "cuda")))
    precision: str = field(default="fp32", metadata=_range(choices=("fp32", "bf16")))
    checkpoint_every_s: float = field(default=0.0, metadata=_range(0))


@dataclass(frozen=True)
class ActiveConfig:
    """Notebook 07's active-query study (:mod:`prefstudy.evaluation.active`).

    ``sessions_per_beta``: simulated sessions at each users' β (every test preference equally
    often, each in a random episode); more narrows the bands over sessions. ``queries``: queries
    per session (the paper's L = 10).
    """

    sessions_per_beta: int = field(default=10_000, metadata=_range(1, 10_000_000))
    queries: int = field(default=10, metadata=_range(1, 30))


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Notebook 08's closed loop (:mod:`prefstudy.evaluation.closed_loop`).

    ``resolution``: K; a posterior is rounded to multiples of 1/K before its expected-cost plan
    is compiled (integer costs for the planner). ``symk_sample``: expected-cost problems per
    (predictor, β_eval) that SymK also solves, to check the pool's argmin against it.
    """

    resolution: int = field(default=100, metadata=_range(1, 100_000))
    symk_sample: int = field(default=3, metadata=_range(0, 1000))


@dataclass(frozen=True)
class StudyConfig:
    """A whole study. ``name`` is the config file's stem; artifacts go to ``data/<name>/``."""

    name: str
    seed: int = field(default=0, metadata=_range(0))
    episodes: EpisodesConfig = field(default_factory=EpisodesConfig)
    preferences: dict[str, SubPreferenceConfig] = field(default_factory=_default_preferences)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    users: UsersConfig = field(default_factory=UsersConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    training: TrainingConfig = field(default_factory=TrainingConfig)
    active: ActiveConfig = field(default_factory=ActiveConfig)
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)

    @property
    def training_seed(self) -> int:
        """``training.seed`` where given, else the study's seed (a seed study: the same data,
        trained again)."""
        return self.seed if self.training.seed is None else self.training.seed

    def section(self, name: str) -> dict[str, Any]:
        """A section as plain data (for manifests). Sub-preference values become a list of
        [value, weight] pairs: manifests are written with sorted keys, and the order of the
        values is each head's class order."""
        plain = to_plain(getattr(self, name))
        if name == "preferences":
            plain = {k: {**v, "values": [[value, weight] for value, weight in v["values"].items()]} for k, v in plain.items()}
        return plain


def to_plain(value: Any) -> Any:
    """Dataclasses, tuples and dicts as JSON-ready plain data."""
    if dataclasses.is_dataclass(value):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [to_plain(v) for v in value]
    return value


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is tuple:
        return "a list"
    if origin is dict:
        return "a mapping"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return "null" if tp is type(None) else getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, key: str, file: str) -> Any:
    def fail(what: str) -> typing.NoReturn:
        raise ConfigError(f"{file}: key '{key}': {what}")

    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in typing.get_args(tp):
            return None
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        for option in inner[:-1]:
            try:
                return _convert(option, value, key, file)
            except ConfigError:
                continue
        if len(inner) > 1 and not isinstance(value, (int, float, str)):
            fail(f"expected {_type_name(tp)}, got {value!r}")
        return _convert(inner[-1], value, key, file)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            fail(f"expected a mapping, got {value!r}")
        return _build(tp, value, file, key + ".")
    if origin is dict:
        if not isinstance(value, dict):
            fail(f"expected a mapping, got {value!r}")
        _, vtype = typing.get_args(tp)
        return {str(k): _convert(vtype, v, f"{key}.{k}", file) for k, v in value.items()}
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            fail(f"expected a list, got {value!r}")
        (inner, *_rest) = typing.get_args(tp)
        return tuple(_convert(inner, v, f"{key}[{i}]", file) for i, v in enumerate(value))
    if tp is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            fail(f"{value!r} is not a finite number")
        return float(value)
    if tp in (int, str, bool) and type(value) is tp:
        return value
    fail(f"expected {_type_name(tp)}, got {value!r}")


def _check_range(spec: dict, value: Any, key: str, file: str) -> None:
    if not spec or value is None:
        return
    lo, hi, choices = spec["lo"], spec["hi"], spec["choices"]
    if choices and value not in choices:
        raise ConfigError(f"{file}: key '{key}': {value!r} is not one of {', '.join(map(str, choices))}")
    if lo is not None and (value <= lo if spec["lo_open"] else value < lo):
        raise ConfigError(f"{file}: key '{key}': {value!r} must be {'>' if spec['lo_open'] else '>='} {lo}")
    if hi is not None and value > hi:
        raise ConfigError(f"{file}: key '{key}': {value!r} must be <= {hi}")


def _build(cls: type, data: dict, file: str, prefix: str = "") -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            allowed = ", ".join(k for k in fields if not (k == "name" and cls is StudyConfig))
            raise ConfigError(f"{file}: unknown key '{prefix}{key}'; allowed keys: {allowed}")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{file}: missing key '{prefix}{name}'")
            continue
        value = _convert(hints[name], data[name], prefix + name, file)
        _check_range(dict(f.metadata), value, prefix + name, file)
        kwargs[name] = value
    return cls(**kwargs)


def _duplicate(values: tuple, key: str, file: str, same=lambda v: v) -> None:
    seen: dict = {}
    for i, v in enumerate(values):
        if same(v) in seen:
            raise ConfigError(f"{file}: key '{key}[{i}]': {v!r} repeats '{key}[{seen[same(v)]}]'; give each once")
        seen[same(v)] = i


def _validate(config: StudyConfig, file: str) -> None:
    if not config.preferences:
        raise ConfigError(f"{file}: key 'preferences': give at least one sub-preference")
    if not config.training.models:
        raise ConfigError(f"{file}: key 'training.models': give at least one model (the paper's: {', '.join(PAPER_MODELS)})")
    _duplicate(config.training.models, "training.models", file,
               lambda m: split_model_name(m, config.training.architecture))
    _duplicate(config.users.betas, "users.betas", file, float)
    names: dict[str, int] = {}
    for i, beta in enumerate(config.users.betas):  # files, models and tables name a beta by its %g form
        name = f"{float(beta):g}"
        if name in names:
            raise ConfigError(f"{file}: key 'users.betas[{i}]': {beta!r} has the same name '{name}' as 'users.betas[{names[name]}]' "
                              "(betas are named by 6 significant digits); give betas that differ there")
        names[name] = i
    for key in ("batch_sizes", "learning_rates"):
        _duplicate(getattr(config.training, key), f"training.{key}", file)
    for architecture, epochs in config.training.max_epochs_by_architecture.items():
        if architecture not in ARCHITECTURES:
            raise ConfigError(f"{file}: key 'training.max_epochs_by_architecture.{architecture}': not an architecture; "
                              f"use one of {', '.join(ARCHITECTURES)}")
        if not epochs > 0:
            raise ConfigError(f"{file}: key 'training.max_epochs_by_architecture.{architecture}': {epochs} must be > 0")
    for name, sub in config.preferences.items():
        if not sub.values:
            raise ConfigError(f"{file}: key 'preferences.{name}.values': give at least one value")
        for value, weight in sub.values.items():
            if not -1.0 <= weight <= 1.0:
                raise ConfigError(f"{file}: key 'preferences.{name}.values.{value}': weight {weight} must lie in [-1, 1]")
    kappa = config.users.kappa
    if (isinstance(kappa, str) and kappa != "fit") or (isinstance(kappa, float) and not kappa > 0):
        raise ConfigError(f"{file}: key 'users.kappa': {kappa!r} must be 'fit' or a number > 0")
    for i, beta in enumerate(config.users.betas):
        if not beta > 0:
            raise ConfigError(f"{file}: key 'users.betas[{i}]': beta {beta} must be > 0 (the noise-free user is always included)")
    fractions = config.dataset.fractions
    if len(fractions) != 3 or any(f <= 0 for f in fractions) or abs(sum(fractions) - 1) > 1e-9:
        raise ConfigError(f"{file}: key 'dataset.fractions': give three positive fractions (train, val, test) summing to 1")
    betas = {f"{b:g}" for b in config.users.betas} | {"none"}
    for i, model in enumerate(config.training.models):
        _, supervision, beta = split_model_name(model, config.training.architecture)
        if supervision not in SUPERVISIONS or beta not in betas or (supervision == "noisy_distribution" and beta == "none"):
            raise ConfigError(
                f"{file}: key 'training.models[{i}]': {model!r} is not [<architecture>_]<supervision>_<beta>; architecture one of "
                f"{', '.join(ARCHITECTURES)}, supervision one of {', '.join(SUPERVISIONS)}, beta one of {', '.join(sorted(betas))} "
                "(noisy_distribution needs a noisy beta)"
            )
    for key in ("batch_sizes", "learning_rates"):
        values = getattr(config.training, key)
        if not values or any(v <= 0 for v in values):
            raise ConfigError(f"{file}: key 'training.{key}': give a non-empty list of positive values")
    for i, subset in enumerate(config.episodes.initially_open or ()):
        for r in subset:
            if r not in RECEPTACLE_NAMES:
                raise ConfigError(
                    f"{file}: key 'episodes.initially_open[{i}]': unknown receptacle {r!r}; allowed: {', '.join(RECEPTACLE_NAMES)}"
                )


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: set = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"key '{key}' given twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def split_model_name(name: str, default_architecture: str = "concat") -> tuple[str, str, str]:
    """``[<architecture>_]<supervision>_<beta>`` -> (architecture, supervision, beta name)."""
    rest, _, beta = name.rpartition("_")
    architecture, _, tail = rest.partition("_")
    if architecture in ARCHITECTURES and tail:
        return architecture, tail, beta
    return default_architecture, rest, beta


def load_config(path: str | Path) -> StudyConfig:
    """Load and validate a study config.

    Raises:
        ConfigError: for a missing file, bad YAML, unknown keys, wrong types or ranges.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found; pass an existing file such as configs/smoke.yaml")
    try:
        data = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{where}: {problem}") from None
    if data is None:
        raise ConfigError(f"{path}: the file is empty; give at least one section (write '{{}}' for every default)")
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping of sections at the top level")
    if "name" in data:
        raise ConfigError(f"{path}: unknown key 'name'; the study's name is the file's stem ({path.stem})")
    config = _build(StudyConfig, {**data, "name": path.stem}, str(path))
    _validate(config, str(path))
    return config
