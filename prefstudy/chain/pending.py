"""Which notebooks of a stage a run must execute: the variants that are stale, or whose executed
copy failed."""

from __future__ import annotations

import json
from pathlib import Path

from ..core.artifacts import PROJECT_ROOT, data_root
from ..core.errors import PrefstudyError
from .stages import is_fresh, upstream_problem, variant_names

NOTEBOOKS = PROJECT_ROOT / "notebooks"


def executed_ok(path: Path) -> bool:
    """An executed notebook that finished without an error (papermill marks failures)."""
    try:
        notebook = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    if notebook.get("metadata", {}).get("papermill", {}).get("exception"):
        return False
    return not any(o.get("output_type") == "error" for c in notebook.get("cells", []) for o in c.get("outputs", []))


def executed_name(spec, variant: str | None) -> str:
    return spec.notebook if variant is None else f"{spec.id}_{variant}.ipynb"


def up_to_date(config, spec, runs_dir: Path, variant: str | None) -> bool:
    """A variant whose artifacts are fresh and whose executed copy finished: a run skips it."""
    return is_fresh(config, spec.id, variant) and executed_ok(runs_dir / executed_name(spec, variant))


def has_work(config, spec, runs_dir: Path, force: bool) -> bool:
    """Whether some variant of the stage will run (so that the data folder will be written)."""
    return force or not all(up_to_date(config, spec, runs_dir, v) for v in variant_names(config, spec))


def stale_variants(config, spec, config_path: Path, runs_dir: Path, force: bool, cell_timeout_s: int | None) -> list[tuple]:
    """(label, variant, ``execute`` arguments) of each variant of a stage to run, after
    checking that its upstream is intact; fresh ones are reported as skipped. A cell may run
    ``cell_timeout_s`` seconds (None: the stage's own limit, ``spec.cell_timeout_s``)."""
    timeout = spec.cell_timeout_s if cell_timeout_s is None else cell_timeout_s
    todo = []
    for variant in variant_names(config, spec):
        label = spec.name if variant is None else f"{spec.name} {variant}"
        output = runs_dir / executed_name(spec, variant)
        if not force and up_to_date(config, spec, runs_dir, variant):
            print(f"[{spec.number}] {label}: up to date, skipped", flush=True)
            continue
        args = [str(NOTEBOOKS / spec.notebook), str(output), str(config_path), "none" if timeout is None else str(timeout)]
        todo.append((label, variant, args + ([variant] if variant else [])))
    problem = upstream_problem(config, spec) if todo else None
    if problem is not None:
        raise PrefstudyError(problem)
    return todo


def missing_artifacts(config, spec) -> str:
    return f"{spec.notebook}: finished without recording its artifacts ({data_root() / config.name / spec.id}/manifest.json)"
