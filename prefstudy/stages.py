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


def stage_inputs(config: StudyConfig, spec: StageSpec) -> dict[str, Any]:
    """What a stage is produced from: its config sections, its upstream content hashes, the
    package's code and the notebook's cells."""
    from . import __version__

    upstream = {}
    for name in spec.upstream:
        manifest = read_manifest(config.name, name)
        upstream[name] = manifest["content_hash"] if manifest else None
    return {
        "config": {s: config.section(s) for s in spec.sections},
        "upstream": upstream,
        "package_version": __version__,
        "code": code_hash(),
        "notebook": notebook_hash(spec),
    }


def input_hash(inputs: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()


def is_fresh(config: StudyConfig, stage: str) -> bool:
    spec = stage_spec(stage)
    return manifest_is_fresh(config.name, spec.id, input_hash(stage_inputs(config, spec)))


@dataclass(frozen=True)
class Stage:
    """A running stage: where its artifacts go and how it records them."""

    config: StudyConfig
    spec: StageSpec

    @classmethod
    def open(cls, config: StudyConfig, stage: str) -> Stage:
        """Start ``stage``; its upstream stages must have finished.

        Raises:
            ArtifactError: naming the missing upstream stage and how to produce it.
        """
        spec = stage_spec(stage)
        for name in spec.upstream:
            if read_manifest(config.name, name) is None:
                raise ArtifactError(
                    f"{stage_dir(config.name, name)}/manifest.json: missing; run stage {name} first "
                    f"(python -m prefstudy run --config configs/{config.name}.yaml --to {name[:2]})"
                )
        stage_dir(config.name, spec.id).mkdir(parents=True, exist_ok=True)
        return cls(config, spec)

    @property
    def folder(self) -> Path:
        return stage_dir(self.config.name, self.spec.id)

    def path(self, name: str) -> Path:
        return self.folder / name

    def upstream_path(self, stage: str, name: str) -> Path:
        path = stage_dir(self.config.name, stage) / name
        if not path.is_file():
            raise ArtifactError(f"{path}: artifact missing; rerun stage {stage}")
        return path

    def finish(self, files: list[str], summary: dict[str, Any]) -> dict[str, Any]:
        """Write the manifest (after every artifact is in place)."""
        inputs = stage_inputs(self.config, self.spec)
        return write_manifest(self.config.name, self.spec.id, input_hash(inputs), inputs, files, summary)
