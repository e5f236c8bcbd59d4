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
from pathlib import Path

from .artifacts import atomic_write_text
from .config import load_config
from .errors import PrefstudyError
from .stages import STAGES, is_fresh

PROJECT_ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = PROJECT_ROOT / "notebooks"


def _select(start: str | None, stop: str | None) -> list:
    numbers = [s.number for s in STAGES]
    for flag, value in (("--from", start), ("--to", stop)):
        if value is not None and value not in numbers:
            raise PrefstudyError(f"{flag} {value}: no such stage; stages are {', '.join(numbers)}")
    lo = numbers.index(start) if start else 0
    hi = numbers.index(stop) if stop else len(numbers) - 1
    return list(STAGES[lo : hi + 1])


def execute_stage(notebook: Path, output: Path, config_path: Path, cell_timeout_s: int) -> None:
    """Run one notebook with papermill (cwd: the project root)."""
    import papermill
    from papermill.exceptions import PapermillExecutionError

    output.parent.mkdir(parents=True, exist_ok=True)
    try:
        papermill.execute_notebook(
            str(notebook), str(output), parameters={"config": str(config_path)},
            cwd=str(PROJECT_ROOT), kernel_name="python3", progress_bar=True,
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


def publish(runs_dir: Path, stages: list) -> None:
    for spec in stages:
        executed = runs_dir / spec.notebook
        if not executed.is_file():
            raise PrefstudyError(f"{executed}: no executed notebook to publish; run without --publish first")
        data = publishable(json.loads(executed.read_text()))
        atomic_write_text(NOTEBOOKS / spec.notebook, json.dumps(data, indent=1, ensure_ascii=False) + "\n")
        print(f"published {NOTEBOOKS / spec.notebook}")


def run_chain(config_path: Path, start: str | None, stop: str | None, force: bool, publish_after: bool,
              runs_root: Path, cell_timeout_s: int) -> None:
    config = load_config(config_path)
    stages = _select(start, stop)
    runs_dir = runs_root / config.name
    for spec in stages:
        if not force and is_fresh(config, spec.id) and (runs_dir / spec.notebook).is_file():
            print(f"[{spec.number}] {spec.name}: up to date, skipped")
            continue
        print(f"[{spec.number}] {spec.name}: running {spec.notebook}")
        started = time.perf_counter()
        execute_stage(NOTEBOOKS / spec.notebook, runs_dir / spec.notebook, Path(config_path), cell_timeout_s)
        if not is_fresh(config, spec.id):
            raise PrefstudyError(f"{spec.notebook}: finished without recording its artifacts (data/{config.name}/{spec.id}/manifest.json)")
        print(f"[{spec.number}] {spec.name}: done in {time.perf_counter() - started:.1f} s")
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
