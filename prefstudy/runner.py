"""The chain runner: executes the numbered notebooks with papermill.

``python -m prefstudy run --config configs/X.yaml [--from 03] [--to 05] [--force] [--publish]``

Executed copies go to ``runs/<config>/``; a stage whose artifacts are fresh is skipped, so an
interrupted run resumes at the first missing or stale stage.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from .artifacts import PROJECT_ROOT, atomic_write_text
from .config import load_config
from .errors import PrefstudyError
from .stages import STAGES, is_fresh, variant_names

NOTEBOOKS = PROJECT_ROOT / "notebooks"


def _select(start: str | None, stop: str | None) -> list:
    numbers = [s.number for s in STAGES]
    for flag, value in (("--from", start), ("--to", stop)):
        if value is not None and value not in numbers:
            raise PrefstudyError(f"{flag} {value}: no such stage; stages are {', '.join(numbers)}")
    lo = numbers.index(start) if start else 0
    hi = numbers.index(stop) if stop else len(numbers) - 1
    return list(STAGES[lo : hi + 1])


def execute_stage(notebook: Path, output: Path, config_path: Path, cell_timeout_s: int, extra: dict | None = None) -> None:
    """Run one notebook with papermill (cwd: the project root)."""
    import papermill
    from papermill.exceptions import PapermillExecutionError

    output.parent.mkdir(parents=True, exist_ok=True)
    try:
        papermill.execute_notebook(
            str(notebook), str(output), parameters={"config": str(config_path), **(extra or {})},
            cwd=str(PROJECT_ROOT), kernel_name="python3", progress_bar=extra is None,
            execution_timeout=cell_timeout_s, request_save_on_cell_execute=True,
        )
    except PapermillExecutionError as error:
        raise PrefstudyError(
            f"{notebook.name} failed in cell {error.exec_count}: {error.ename}: {error.evalue} (executed copy: {output})"
        ) from None


def publishable(notebook: dict) -> dict:
    """A copy without papermill metadata, injected parameters or volatile metadata, with
    execution counts renumbered 1, 2, ..."""
    out = copy.deepcopy(notebook)
    out["metadata"].pop("papermill", None)
    cells = []
    count = 0
    for cell in out["cells"]:
        if "injected-parameters" in cell.get("metadata", {}).get("tags", []):
            continue
        cell["metadata"].pop("papermill", None)
        cell["metadata"].pop("execution", None)
        if cell["cell_type"] == "code":
            count += 1
            cell["execution_count"] = count
            for o in cell.get("outputs", []):
                if "execution_count" in o:
                    o["execution_count"] = count
        cells.append(cell)
    out["cells"] = cells
    return out


def executed_name(spec, variant: str | None) -> str:
    return spec.notebook if variant is None else f"{spec.id}_{variant}.ipynb"


def default_variant(spec) -> str | None:
    """The model a variant notebook's own parameters cell names (what the committed copy shows)."""
    if not spec.variants:
        return None
    cells = json.loads((NOTEBOOKS / spec.notebook).read_text())["cells"]
    source = "".join(next(c for c in cells if "parameters" in c["metadata"].get("tags", []))["source"])
    return source.split('model: str = "')[1].split('"')[0]


def publish(runs_dir: Path, stages: list) -> None:
    for spec in stages:
        executed = runs_dir / executed_name(spec, default_variant(spec))
        if not executed.is_file():
            raise PrefstudyError(f"{executed}: no executed notebook to publish; run without --publish first")
        data = publishable(json.loads(executed.read_text()))
        atomic_write_text(NOTEBOOKS / spec.notebook, json.dumps(data, indent=1, ensure_ascii=False) + "\n")
        print(f"published {NOTEBOOKS / spec.notebook}")


def _run_variant(config, spec, variant, config_path: Path, runs_dir: Path, force: bool, cell_timeout_s: int) -> str:
    label = spec.name if variant is None else f"{spec.name} {variant}"
    output = runs_dir / executed_name(spec, variant)
    if not force and is_fresh(config, spec.id, variant) and output.is_file():
        return f"[{spec.number}] {label}: up to date, skipped"
    print(f"[{spec.number}] {label}: running {spec.notebook}", flush=True)
    started = time.perf_counter()
    execute_stage(NOTEBOOKS / spec.notebook, output, config_path, cell_timeout_s, None if variant is None else {"model": variant})
    if not is_fresh(config, spec.id, variant):
        raise PrefstudyError(f"{spec.notebook}: finished without recording its artifacts (data/{config.name}/{spec.id}/manifest.json)")
    return f"[{spec.number}] {label}: done in {time.perf_counter() - started:.1f} s"


def run_chain(config_path: Path, start: str | None, stop: str | None, force: bool, publish_after: bool,
              runs_root: Path, cell_timeout_s: int) -> None:
    config = load_config(config_path)
    stages = _select(start, stop)
    runs_dir = runs_root / config.name
    # the notebooks run in the project root: hand them a path that holds there
    resolved = Path(config_path).resolve()
    config_path = resolved.relative_to(PROJECT_ROOT) if resolved.is_relative_to(PROJECT_ROOT) else resolved
    for spec in stages:
        variants = variant_names(config, spec)
        workers = config.training.parallel if spec.variants else 1
        # independent models train in parallel processes (one papermill kernel each)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(_run_variant, config, spec, v, Path(config_path), runs_dir, force, cell_timeout_s) for v in variants]
            for future in futures:
                print(future.result(), flush=True)
    if publish_after:
        publish(runs_dir, stages)
    print(f"results: executed notebooks in {runs_dir}/, artifacts in data/{config.name}/, figures in figures/{config.name}/")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m prefstudy")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="execute the notebook chain with papermill")
    run.add_argument("--config", required=True, type=Path)
    run.add_argument("--from", dest="start")
    run.add_argument("--to", dest="stop")
    run.add_argument("--force", action="store_true", help="rerun stages even when their artifacts are fresh")
    run.add_argument("--publish", action="store_true", help="copy the executed notebooks back to notebooks/")
    run.add_argument("--runs-dir", type=Path, default=Path("runs"))
    run.add_argument("--cell-timeout", type=int, default=1800, help="seconds a notebook cell may run")
    args = parser.parse_args(argv)
    try:
        run_chain(args.config, args.start, args.stop, args.force, args.publish, args.runs_dir, args.cell_timeout)
    except PrefstudyError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0
