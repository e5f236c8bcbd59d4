"""Publishing: the executed notebooks copied back to ``notebooks/``, as a set."""

from __future__ import annotations

import copy
import json
import os
import signal
import sys
from pathlib import Path

from ..core.errors import PrefstudyError
from . import pending
from .pending import executed_name, executed_ok

# The kernel JupyterLab and nbval start (ipykernel's spec), as JupyterLab records it in a notebook.


KERNELSPEC = {"display_name": "Python 3 (ipykernel)", "language": "python", "name": "python3"}


def publishable(notebook: dict) -> dict:
    """A copy without papermill metadata, injected parameters or volatile metadata, with
    execution counts renumbered 1, 2, ..."""
    out = copy.deepcopy(notebook)
    out["metadata"].pop("papermill", None)
    # what JupyterLab writes on opening: a notebook that already says it is not marked modified
    out["metadata"]["kernelspec"] = dict(KERNELSPEC)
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


def default_variant(spec) -> str | None:
    """The model a variant notebook's own parameters cell names (what the committed copy shows)."""
    if not spec.variants:
        return None
    cells = json.loads((pending.NOTEBOOKS / spec.notebook).read_text())["cells"]
    source = "".join(next(c for c in cells if "parameters" in c["metadata"].get("tags", []))["source"])
    return source.split('model: str = "')[1].split('"')[0]


def _write_staged(temporary: Path, text: str) -> None:
    """Write one notebook beside its target.

    Raises:
        PrefstudyError: naming the file when it cannot be written (a full disk, say).
    """
    try:
        temporary.write_text(text)
    except OSError as error:
        raise PrefstudyError(f"{temporary}: cannot write it ({error.strerror}); notebooks/ is unchanged: "
                             "free some space (or fix the folder) and publish again") from None


def publish(runs_dir: Path, stages: list) -> None:
    """Copy the executed notebooks back to ``notebooks/`` as a set: all are checked and written
    beside their targets first, then renamed over them with Ctrl-C and SIGTERM held back, so
    that an interruption leaves ``notebooks/`` all old or all new, and says which."""
    staged: list[tuple[Path, Path]] = []
    renamed = False
    try:
        for spec in stages:
            executed = runs_dir / executed_name(spec, default_variant(spec))
            if not executed.is_file():
                raise PrefstudyError(f"{executed}: no executed notebook to publish; run without --publish first")
            if not executed_ok(executed):
                raise PrefstudyError(f"{executed}: its execution failed; fix the error and run again before --publish")
            target = pending.NOTEBOOKS / spec.notebook
            temporary = target.with_name(f".{target.name}.publishing")
            staged.append((temporary, target))  # before writing: a write that fails half-way is removed too
            _write_staged(temporary, json.dumps(publishable(json.loads(executed.read_text())), indent=1, ensure_ascii=False) + "\n")
        held: list[int] = []  # Ctrl-C and SIGTERM wait until every notebook is renamed
        previous = {s: signal.signal(s, lambda signum, frame: held.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            for temporary, target in staged:
                os.replace(temporary, target)
            renamed = True
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)
        if held:  # deliver the first held signal to its own handler (SIGTERM's records exit status 143)
            handler = previous[held[0]]
            if callable(handler):
                handler(held[0], None)
            raise KeyboardInterrupt
    except (KeyboardInterrupt, SystemExit):
        if renamed:
            print("interrupted after publishing: every notebook in notebooks/ is new", file=sys.stderr, flush=True)
        else:
            print("interrupted while publishing: notebooks/ is unchanged (every notebook as it was)", file=sys.stderr, flush=True)
        raise
    finally:
        for temporary, _ in staged:
            temporary.unlink(missing_ok=True)
    for _, target in staged:
        print(f"published {target}")


def publish_notebook(executed: Path, target: Path) -> None:
    """One executed notebook outside the chain (notebook 10) copied back to ``target``, atomically."""
    if not executed_ok(executed):
        raise PrefstudyError(f"{executed}: its execution failed; fix the error and run again before --publish")
    temporary = target.with_name(f".{target.name}.publishing")
    try:
        _write_staged(temporary, json.dumps(publishable(json.loads(executed.read_text())), indent=1, ensure_ascii=False) + "\n")
        os.replace(temporary, target)
    finally:
        temporary.unlink(missing_ok=True)
    print(f"published {target}")
