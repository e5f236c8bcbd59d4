"""The study's stages: one numbered notebook each, with the config sections and upstream
stages it depends on."""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.artifacts import (
    atomic_write_bytes,
    atomic_write_text,
    data_root,
    drawn_figures,
    figures_root,
    file_sha256,
    folder_snapshot_hash,
    manifest_is_fresh,
    manifest_problem,
    read_manifest,
    stage_dir,
    write_manifest,
)
from ..core.config import SCHEDULING_KEYS, StudyConfig
from ..core.errors import ArtifactError


@dataclass(frozen=True)
class StageSpec:
    """A stage: ``notebook`` under ``notebooks/``, the config ``sections`` it reads and the
    ``upstream`` stages whose artifacts it reads."""

    number: str
    name: str
    sections: tuple[str, ...]
    upstream: tuple[str, ...]
    variants: bool = False  # one run per model of ``training.models`` (papermill parameter ``model``)
    # folders under data/<config>/ that the stage reads from outside the chain (their content
    # enters its identity: a session saved after notebook 06 ran makes it stale)
    external: tuple[str, ...] = ()
    # notebook parameters naming companion configs whose results the stage shows (the other
    # readings of the split, the seed studies, the robustness study): their 04 and 05 content enters its identity
    companions: tuple[str, ...] = ()
    # seconds one cell may run when the command line gives none; None: no limit (a training
    # notebook's cell trains as long as its study needs, bounded by patience and max_epochs:
    # hours for a Table I model on a CPU)
    cell_timeout_s: int | None = 1800

    @property
    def id(self) -> str:
        return f"{self.number}_{self.name}"

    @property
    def notebook(self) -> str:
        return f"{self.id}.ipynb"


STAGES: tuple[StageSpec, ...] = (
    StageSpec("01", "pddl_domain", ("seed", "episodes", "preferences", "planner"), ()),
    StageSpec("02", "trajectory_pool", ("planner",), ("01_pddl_domain",)),
    StageSpec("03", "simulated_users", ("seed", "users", "dataset"), ("01_pddl_domain", "02_trajectory_pool")),
    StageSpec("04", "targets_and_baselines", ("seed", "users"), ("03_simulated_users",)),
    StageSpec("05", "train_model", ("seed", "users", "training"), ("02_trajectory_pool", "03_simulated_users", "04_targets_and_baselines"), variants=True,
              cell_timeout_s=None),
    StageSpec("06", "results_table", ("seed",), ("04_targets_and_baselines", "05_train_model"), external=("sessions",),
              companions=("ablation_config", "leaky_config", "robustness_config", "seed_configs")),
    StageSpec("07", "active_queries", ("seed", "users", "active"), ("02_trajectory_pool", "03_simulated_users", "05_train_model"),
              companions=("robustness_config",)),
    StageSpec("08", "closed_loop", ("seed", "users", "planner", "closed_loop"),
              ("02_trajectory_pool", "03_simulated_users", "04_targets_and_baselines", "05_train_model")),
)
STAGE_BY_ID = {s.id: s for s in STAGES}


def stage_spec(stage: str) -> StageSpec:
    if stage not in STAGE_BY_ID:
        raise ArtifactError(f"unknown stage {stage!r}; stages: {', '.join(STAGE_BY_ID)}")
    return STAGE_BY_ID[stage]


@functools.cache
def code_hash() -> str:
    """SHA-256 of the package's source and reference data (``*.py``, ``*.csv``): a change of
    either makes every stage stale."""
    return source_hash(Path(__file__).resolve().parents[1])


def source_hash(package: Path) -> str:
    """SHA-256 of the ``*.py`` and ``*.csv`` files under ``package``, by relative path."""
    digest = hashlib.sha256()
    for path in sorted([*package.rglob("*.py"), *package.rglob("*.csv")]):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def notebook_hash(spec: StageSpec, folder: Path | None = None) -> str | None:
    """SHA-256 of the notebook's cell sources (not its outputs, which publishing rewrites)."""
    path = (folder or Path(__file__).resolve().parents[2] / "notebooks") / spec.notebook
    if not path.is_file():
        return None
    cells = json.loads(path.read_text())["cells"]
    return hashlib.sha256(json.dumps([c["source"] for c in cells]).encode()).hexdigest()


def variant_names(config: StudyConfig, spec: StageSpec) -> tuple[str | None, ...]:
    return tuple(config.training.models) if spec.variants else (None,)


def _stage_key(spec: StageSpec, variant: str | None) -> str:
    return spec.id if variant is None else f"{spec.id}/{variant}"


def upstream_hash(config: StudyConfig, spec: StageSpec) -> str | None:
    """Content hash of a finished stage whose files still match their manifest; None when it
    has not finished, or when a file of it changed (so that every stage downstream is stale).

    For a stage with variants: a hash over the variants that have finished (a table can be
    drawn from the models trained so far), None when none has, or when one is damaged.
    """
    found = {}
    for variant in variant_names(config, spec):
        key = _stage_key(spec, variant)
        if manifest_problem(config.name, key) is not None:
            return None
        manifest = read_manifest(config.name, key)
        if manifest is not None:
            found[str(variant)] = manifest["content_hash"]
        elif not spec.variants:
            return None
    if not found:
        return None
    return found["None"] if not spec.variants else hashlib.sha256(json.dumps(found, sort_keys=True).encode()).hexdigest()


def external_hash(config: StudyConfig, spec: StageSpec) -> dict[str, str]:
    """Per external folder of the stage: a SHA-256 over its ``*.json`` files' names and
    contents (an empty or missing folder hashes as no files; the files a stage reads, so
    that a temporary file of a write in progress is not part of it)."""
    out = {}
    for name in spec.external:
        folder = data_root() / config.name / name
        files = sorted(folder.glob("*.json")) if folder.is_dir() else []
        out[name] = folder_snapshot_hash({p.name: file_sha256(p) for p in files if p.is_file()})
    return out


COMPANION_STAGES = ("04_targets_and_baselines", "05_train_model")


def companion_hashes(spec: StageSpec, parameters: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per companion parameter of the stage (a config file, or a list of them): each config's
    name and the content hashes of its stages 04 and 05 (None where not run), so that
    retraining a companion makes the stage stale."""
    from ..core.artifacts import PROJECT_ROOT
    from ..core.config import load_config

    values = {**notebook_parameters(spec), **(parameters or {})}
    out = {}
    for key in spec.companions:
        out[key] = []
        for value in values[key] if isinstance(values[key], (list, tuple)) else [values[key]]:
            path = Path(value)
            companion = load_config(path if path.is_absolute() else PROJECT_ROOT / path)
            out[key].append({"config": companion.name,
                             **{stage: upstream_hash(companion, STAGE_BY_ID[stage]) for stage in COMPANION_STAGES}})
    return out


def _identity_section(config: StudyConfig, name: str) -> Any:
    section = config.section(name)
    for key in SCHEDULING_KEYS if name == "training" else ():
        section.pop(key, None)
    return section


@functools.cache
def notebook_parameters(spec: StageSpec) -> dict[str, Any]:
    """The defaults of the notebook's ``parameters`` cell (plain literals), by name."""
    import ast

    path = Path(__file__).resolve().parents[2] / "notebooks" / spec.notebook
    cells = json.loads(path.read_text())["cells"]
    cell = next(c for c in cells if "parameters" in c.get("metadata", {}).get("tags", []))
    out = {}
    for node in ast.parse("".join(cell["source"])).body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = ast.literal_eval(node.value)
        elif isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
            out[node.targets[0].id] = ast.literal_eval(node.value)
    return out


# Parameters that name the run rather than change it: the config (its content is in the
# identity) and the model (the variant).
RUN_PARAMETERS = ("config", "model")


def identity_parameters(spec: StageSpec, given: dict[str, Any] | None = None) -> dict[str, Any]:
    """The effective notebook parameters that are part of the stage's identity."""
    values = {**notebook_parameters(spec), **(given or {})}
    return {k: v for k, v in values.items() if k not in RUN_PARAMETERS}


def stage_inputs(config: StudyConfig, spec: StageSpec, variant: str | None = None,
                 parameters: dict[str, Any] | None = None) -> dict[str, Any]:
    """What a stage is produced from: its config sections (less scheduling keys), its upstream
    content hashes, the package's code, the notebook's cells and its effective parameters."""
    from .. import __version__

    upstream = {name: upstream_hash(config, STAGE_BY_ID[name]) for name in spec.upstream}
    return {
        "config": {s: _identity_section(config, s) for s in spec.sections},
        "parameters": identity_parameters(spec, parameters),
        "upstream": upstream,
        "package_version": __version__,
        "code": code_hash(),
        "notebook": notebook_hash(spec),
        "variant": variant,
        **({"external": external_hash(config, spec)} if spec.external else {}),
        **({"companions": companion_hashes(spec, parameters)} if spec.companions else {}),
    }


def input_hash(inputs: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def upstream_problem(config: StudyConfig, spec: StageSpec) -> str | None:
    """One line naming an upstream file that no longer matches its manifest (edited,
    truncated, deleted) and the command that rebuilds it; None when every upstream file that
    exists is intact."""
    for name in spec.upstream:
        upstream = STAGE_BY_ID[name]
        for variant in variant_names(config, upstream):
            problem = manifest_problem(config.name, _stage_key(upstream, variant))
            if problem is not None:
                return f"{problem}; rebuild it: python -m prefstudy run --config configs/{config.name}.yaml --from {name[:2]}"
    return None


def is_fresh(config: StudyConfig, stage: str, variant: str | None = None) -> bool:
    """Whether the stage's recorded artifacts were made from what ``config`` now gives, and so
    were those of every stage upstream of it (as the runner's ``--from`` check demands: an
    edited ``users.tau`` makes 03 stale, and with it 06, whose own inputs hold no ``users``)."""
    return _fresh(config, stage_spec(stage), variant, {})


def _fresh(config: StudyConfig, spec: StageSpec, variant: str | None, memo: dict[str, bool]) -> bool:
    key = _stage_key(spec, variant)
    if key not in memo:
        own = manifest_is_fresh(config.name, key, input_hash(stage_inputs(config, spec, variant)))
        memo[key] = own and all(_upstream_fresh(config, STAGE_BY_ID[name], memo) for name in spec.upstream)
    return memo[key]


def _upstream_fresh(config: StudyConfig, spec: StageSpec, memo: dict[str, bool]) -> bool:
    """Every variant of an upstream stage is fresh; a model not trained yet does not count
    (tables are drawn from the models trained so far, as in :func:`stale_problem`)."""
    for variant in variant_names(config, spec):
        key = _stage_key(spec, variant)
        if spec.variants and read_manifest(config.name, key) is None and manifest_problem(config.name, key) is None:
            continue
        if not _fresh(config, spec, variant, memo):
            return False
    return True


def stage_outcome(config: StudyConfig, stage: str, variant: str | None = None) -> tuple[bool, list[str]]:
    """How a stage's run ended, for the runner: (finished, lines to print).

    Finished means its manifest records today's inputs; for a stage that reads external folders
    (sessions), also when only those changed while it ran: it scored the snapshot it read, and is
    stale for the next run, which is said. The lines also count the sessions the stage refused.
    """
    spec = stage_spec(stage)
    if is_fresh(config, stage, variant):
        finished, notes = True, []
    else:
        manifest = read_manifest(config.name, _stage_key(spec, variant))
        inputs = json.loads(json.dumps(stage_inputs(config, spec, variant)))  # as the manifest holds them
        recorded = (manifest or {}).get("inputs", {})
        finished = bool(spec.external) and manifest is not None and \
            {k: v for k, v in recorded.items() if k != "external"} == {k: v for k, v in inputs.items() if k != "external"}
        notes = [f"{', '.join(spec.external)} changed while it ran: it scored what it read, and reruns next time"] if finished else []
    manifest = read_manifest(config.name, _stage_key(spec, variant)) if finished else None
    sessions = (manifest or {}).get("summary", {}).get("sessions") or {}
    if sessions:
        notes.append("sessions: " + ", ".join(f"{sessions[kind]} {kind}" for kind in ("scored", "incomplete", "experimenter", "refused")
                                              if kind in sessions)
                     + (f" (the refused ones are listed in its notebook, runs/{config.name}/{spec.notebook})" if sessions.get("refused") else ""))
    return finished, notes


def stale_problem(config: StudyConfig, specs: tuple[StageSpec, ...] | list[StageSpec], config_path: str) -> str | None:
    """One line naming the first of ``specs`` whose recorded artifacts were made from other
    inputs than ``config`` now gives (a config, code or reference-data change), with the
    ``--from`` that rebuilds it; None when every one that has run is fresh. A stage without
    variants that has not run is named too; a model not trained yet is not (tables are drawn
    from the models trained so far)."""
    for spec in specs:
        for variant in variant_names(config, spec):
            key = _stage_key(spec, variant)
            damaged = manifest_problem(config.name, key)
            if damaged is not None:
                return f"{damaged}; rebuild it: python -m prefstudy run --config {config_path} --from {spec.number}"
            if read_manifest(config.name, key) is None:
                if spec.variants:
                    continue
                return (f"{stage_dir(config.name, key)}/manifest.json: stage {spec.id} has not run for {config_path}; "
                        f"run it: python -m prefstudy run --config {config_path} --from {spec.number}")
            if not is_fresh(config, spec.id, variant):
                return (f"{stage_dir(config.name, key)}: stage {key} was made from other inputs than {config_path} now gives "
                        f"(a config, code or data change); rebuild it: python -m prefstudy run --config {config_path} "
                        f"--from {spec.number}")
    return None


@dataclass(frozen=True)
class Stage:
    """A running stage: where its artifacts go and how it records them."""

    config: StudyConfig
    spec: StageSpec
    variant: str | None = None

    parameters: dict[str, Any] | None = None

    @classmethod
    def open(cls, config: StudyConfig, stage: str, variant: str | None = None, parameters: dict[str, Any] | None = None) -> Stage:
        """Start ``stage``; its upstream stages must have finished, and their files must still
        match their manifests (a stage never reads an edited or damaged artifact).

        Raises:
            ArtifactError: naming the missing or changed upstream file and how to rebuild it.
        """
        spec = stage_spec(stage)
        problem = upstream_problem(config, spec)
        if problem is not None:
            raise ArtifactError(problem)
        for name in spec.upstream:
            upstream = STAGE_BY_ID[name]
            if upstream_hash(config, upstream) is None:
                raise ArtifactError(
                    f"{stage_dir(config.name, name)}/manifest.json: missing; run stage {name} first "
                    f"(python -m prefstudy run --config configs/{config.name}.yaml --to {name[:2]})"
                )
        # intact is not enough: an upstream stage made for another version of this config
        # (say an edited users.tau) must not feed this one
        problem = stale_problem(config, [STAGE_BY_ID[name] for name in spec.upstream], f"configs/{config.name}.yaml")
        if problem is not None:
            raise ArtifactError(problem)
        if spec.variants and variant not in config.training.models:
            raise ArtifactError(f"stage {stage}: model {variant!r} is not in training.models of configs/{config.name}.yaml")
        stage_dir(config.name, _stage_key(spec, variant)).mkdir(parents=True, exist_ok=True)
        if parameters is None:
            from .notebook import current_parameters

            parameters = current_parameters()
        return cls(config, spec, variant, parameters)

    @property
    def folder(self) -> Path:
        return stage_dir(self.config.name, _stage_key(self.spec, self.variant))

    def path(self, name: str) -> Path:
        return self.folder / name

    def upstream_path(self, stage: str, name: str) -> Path:
        path = stage_dir(self.config.name, stage) / name
        if not path.is_file():
            raise ArtifactError(f"{path}: artifact missing; rerun stage {stage}")
        return path

    def write_csv(self, name: str, frame: Any, **options: Any) -> Path:
        """Write a DataFrame as ``name`` in the stage's folder, atomically."""
        atomic_write_text(self.path(name), frame.to_csv(**options))
        return self.path(name)

    def write_torch(self, name: str, value: Any) -> Path:
        """``torch.save`` into the stage's folder, atomically."""
        import io

        import torch

        buffer = io.BytesIO()
        torch.save(value, buffer)
        atomic_write_bytes(self.path(name), buffer.getvalue())
        return self.path(name)

    def finish(self, files: list[str], summary: dict[str, Any], external: dict[str, str] | None = None) -> dict[str, Any]:
        """Write the manifest (after every artifact is in place), with the figures this
        kernel drew for the config.

        Args:
            external: per external folder, the hash of the files the stage actually read
                (:func:`prefstudy.core.artifacts.folder_snapshot_hash` of them); a folder not given is hashed now. A
                file saved into the folder while the stage ran then makes the stage stale.
        """
        inputs = stage_inputs(self.config, self.spec, self.variant, self.parameters)
        if external and "external" in inputs:
            inputs["external"] = {**inputs["external"], **{k: v for k, v in external.items() if k in inputs["external"]}}
        mine = [f for f in drawn_figures() if f.resolve().is_relative_to((figures_root() / self.config.name).resolve())]
        return write_manifest(self.config.name, _stage_key(self.spec, self.variant), input_hash(inputs), inputs, files, summary, mine)
