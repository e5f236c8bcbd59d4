"""The study's stages: one numbered notebook each, with the config sections and upstream
stages it depends on."""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .artifacts import manifest_is_fresh, read_manifest, stage_dir, write_manifest
from .config import StudyConfig
from .errors import ArtifactError


@dataclass(frozen=True)
class StageSpec:
    """A stage: ``notebook`` under ``notebooks/``, the config ``sections`` it reads and the
    ``upstream`` stages whose artifacts it reads."""

    number: str
    name: str
    sections: tuple[str, ...]
    upstream: tuple[str, ...]
    variants: bool = False  # one run per model of ``training.models`` (papermill parameter ``model``)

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
    StageSpec("05", "train_model", ("seed", "users", "training"), ("02_trajectory_pool", "03_simulated_users", "04_targets_and_baselines"), variants=True),
    StageSpec("06", "results_table", ("seed",), ("04_targets_and_baselines", "05_train_model")),
)
STAGE_BY_ID = {s.id: s for s in STAGES}


def stage_spec(stage: str) -> StageSpec:
    if stage not in STAGE_BY_ID:
        raise ArtifactError(f"unknown stage {stage!r}; stages: {', '.join(STAGE_BY_ID)}")
    return STAGE_BY_ID[stage]


@functools.cache
def code_hash() -> str:
    """SHA-256 of the package's source: a code change makes every stage stale."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def notebook_hash(spec: StageSpec) -> str | None:
    """SHA-256 of the notebook's cell sources (not its outputs, which publishing rewrites)."""
    path = Path(__file__).resolve().parent.parent / "notebooks" / spec.notebook
    if not path.is_file():
        return None
    cells = json.loads(path.read_text())["cells"]
    return hashlib.sha256(json.dumps([c["source"] for c in cells]).encode()).hexdigest()


def variant_names(config: StudyConfig, spec: StageSpec) -> tuple[str | None, ...]:
    return tuple(config.training.models) if spec.variants else (None,)


def _stage_key(spec: StageSpec, variant: str | None) -> str:
    return spec.id if variant is None else f"{spec.id}/{variant}"


def upstream_hash(config: StudyConfig, spec: StageSpec) -> str | None:
    """Content hash of a finished stage; None when it has not finished.

    For a stage with variants: a hash over the variants that have finished (a table can be
    drawn from the models trained so far), None when none has.
    """
    found = {}
    for variant in variant_names(config, spec):
        manifest = read_manifest(config.name, _stage_key(spec, variant))
        if manifest is not None:
            found[str(variant)] = manifest["content_hash"]
        elif not spec.variants:
            return None
    if not found:
        return None
    return found["None"] if not spec.variants else hashlib.sha256(json.dumps(found, sort_keys=True).encode()).hexdigest()


def stage_inputs(config: StudyConfig, spec: StageSpec, variant: str | None = None) -> dict[str, Any]:
    """What a stage is produced from: its config sections, its upstream content hashes, the
    package's code and the notebook's cells."""
    from . import __version__

    upstream = {name: upstream_hash(config, STAGE_BY_ID[name]) for name in spec.upstream}
    return {
        "config": {s: config.section(s) for s in spec.sections},
        "upstream": upstream,
        "package_version": __version__,
        "code": code_hash(),
        "notebook": notebook_hash(spec),
        "variant": variant,
    }


def input_hash(inputs: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def is_fresh(config: StudyConfig, stage: str, variant: str | None = None) -> bool:
    spec = stage_spec(stage)
    return manifest_is_fresh(config.name, _stage_key(spec, variant), input_hash(stage_inputs(config, spec, variant)))


@dataclass(frozen=True)
class Stage:
    """A running stage: where its artifacts go and how it records them."""

    config: StudyConfig
    spec: StageSpec
    variant: str | None = None

    @classmethod
    def open(cls, config: StudyConfig, stage: str, variant: str | None = None) -> Stage:
        """Start ``stage``; its upstream stages must have finished.

        Raises:
            ArtifactError: naming the missing upstream stage and how to produce it.
        """
        spec = stage_spec(stage)
        for name in spec.upstream:
            if upstream_hash(config, STAGE_BY_ID[name]) is None:
                raise ArtifactError(
                    f"{stage_dir(config.name, name)}/manifest.json: missing; run stage {name} first "
                    f"(python -m prefstudy run --config configs/{config.name}.yaml --to {name[:2]})"
                )
        if spec.variants and variant not in config.training.models:
            raise ArtifactError(f"stage {stage}: model {variant!r} is not in training.models of configs/{config.name}.yaml")
        stage_dir(config.name, _stage_key(spec, variant)).mkdir(parents=True, exist_ok=True)
        return cls(config, spec, variant)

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

    def finish(self, files: list[str], summary: dict[str, Any]) -> dict[str, Any]:
        """Write the manifest (after every artifact is in place)."""
        inputs = stage_inputs(self.config, self.spec, self.variant)
        return write_manifest(self.config.name, _stage_key(self.spec, self.variant), input_hash(inputs), inputs, files, summary)
