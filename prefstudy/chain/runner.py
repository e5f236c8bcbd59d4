"""The chain runner: executes the numbered notebooks with papermill.

``python -m prefstudy run --config configs/X.yaml [--from 03] [--to 05] [--force] [--publish]``
``python -m prefstudy sweep --config configs/X.yaml [--address HEAD:6379] [same options]``: the
same chain, with notebook 05's training runs as Ray tasks (``prefstudy.chain.sweep``).

Executed copies go to ``runs/<config>/`` (at the project root); a stage whose artifacts are
fresh is skipped, so an interrupted run resumes at the first missing or stale stage.

Each notebook runs in a child process (``python -m prefstudy execute``) in its own session,
so that Ctrl-C reaches the runner alone: it interrupts every kernel and planner of the run,
waits a few seconds for them to clean up, kills what is left, and says what finished and how
to resume. One run at a time holds a data folder (an OS lock on ``<data>/<config>/.run.lock``).
"""

from __future__ import annotations

import fcntl
import os
import signal
import sys
import time
from pathlib import Path

from ..core.artifacts import DATA_ROOT_ENV, FIGURES_ROOT_ENV, PROJECT_ROOT, data_root, figures_root
from ..core.config import load_config
from ..core.errors import PrefstudyError
from .children import Child, repeated_lines, resumed_note, stop_children
from .pending import has_work, missing_artifacts, stale_variants
from .publish import publish
from .stages import STAGES, stage_outcome, stale_problem

RUNS_ROOT = PROJECT_ROOT / "runs"
KERNEL_START_TRIES = 3  # a kernel that fails to start (jupyter_client's two messages below) is started again
KERNEL_START_FAILURES = ("Kernel died before replying to kernel_info", "Kernel didn't respond in")


def _select(start: str | None, stop: str | None) -> list:
    numbers = [s.number for s in STAGES]
    for flag, value in (("--from", start), ("--to", stop)):
        if value is not None and value not in numbers:
            raise PrefstudyError(f"{flag} {value}: no such stage; stages are {', '.join(numbers)}")
    lo = numbers.index(start) if start else 0
    hi = numbers.index(stop) if stop else len(numbers) - 1
    if lo > hi:
        raise PrefstudyError(f"--from {start} --to {stop}: the range is empty; --from must not come after --to")
    return list(STAGES[lo : hi + 1])


# Outside the chain: it reads only committed results (python -m prefstudy report).
REPORT_NOTEBOOK = "10_against_the_paper.ipynb"


def execute_stage(notebook: Path, output: Path, config_path: Path, cell_timeout_s: int | None, extra: dict | None = None) -> None:
    """Run one notebook with papermill (cwd: the project root); a cell may run ``cell_timeout_s``
    seconds (None: no limit)."""
    import papermill
    from nbclient.exceptions import CellTimeoutError, DeadKernelError
    from papermill.exceptions import PapermillExecutionError

    output.parent.mkdir(parents=True, exist_ok=True)
    for attempt in range(KERNEL_START_TRIES):
        try:
            papermill.execute_notebook(
                str(notebook), str(output), parameters={"config": str(config_path), **(extra or {})},
                cwd=str(PROJECT_ROOT), kernel_name="python3", progress_bar=extra is None,
                execution_timeout=cell_timeout_s, request_save_on_cell_execute=True,
            )
            return
        except PapermillExecutionError as error:
            raise PrefstudyError(
                f"{notebook.name} failed in cell {error.exec_count}: {error.ename}: {error.evalue} (executed copy: {output})"
            ) from None
        except CellTimeoutError as error:
            raise PrefstudyError(
                f"{notebook.name}: a cell ran longer than the cell timeout ({cell_timeout_s} s: "
                f"{str(error).splitlines()[0]}); what it saved is kept (a training resumes from its checkpoint): "
                f"rerun with a larger --cell-timeout (executed copy: {output})"
            ) from None
        except DeadKernelError:  # before RuntimeError, its base: the kernel started and then died
            raise PrefstudyError(
                f"{notebook.name}: the kernel died while the notebook ran (killed by a signal, or by the OOM killer "
                f"when memory ran out); what it saved is kept, rerun to resume (executed copy: {output})"
            ) from None
        except RuntimeError as error:
            # kernels started at the same moment by several processes can race for a TCP port, or
            # miss the start-up timeout on a loaded machine; nothing of the notebook has run yet
            if not any(failure in str(error) for failure in KERNEL_START_FAILURES) or attempt == KERNEL_START_TRIES - 1:
                raise PrefstudyError(f"{notebook.name}: the kernel did not start ({error}) (executed copy: {output})") from None


class RunLock:
    """An exclusive OS lock on one config's data folder, naming its holder's PID and config.
    Taken only when a stage will write there (:meth:`acquire`), so that a run whose stages
    are all fresh works on a read-only data folder."""

    def __init__(self, config_name: str, config_file: Path) -> None:
        self.path = data_root() / config_name / ".run.lock"
        self.config_file = config_file
        self.handle = None

    def acquire(self) -> None:
        if self.handle is not None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            handle = open(self.path, "a+")
        except OSError as error:
            raise PrefstudyError(f"{self.path.parent}: cannot write here ({error.strerror}), and a stage of {self.config_file} "
                                 "must run; make the folder writable or point PREFSTUDY_DATA at a writable one") from None
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            pid, _, config = handle.read().strip().partition(" ")
            handle.close()
            raise PrefstudyError(f"{self.path}: another run ({config or 'unknown config'}, PID {pid or 'unknown'}) holds this "
                                 "data folder; wait for it to finish or stop it") from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()} {self.config_file}")
        handle.flush()
        self.handle = handle

    def release(self) -> None:
        if self.handle is not None:
            fcntl.flock(self.handle, fcntl.LOCK_UN)
            self.handle.close()
            self.handle = None

    def __enter__(self) -> RunLock:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def check_roots() -> None:
    """``PREFSTUDY_DATA`` and ``PREFSTUDY_FIGURES`` must name folders (or nothing yet)."""
    for variable, root in ((DATA_ROOT_ENV, data_root()), (FIGURES_ROOT_ENV, figures_root())):
        if root.exists() and not root.is_dir():
            raise PrefstudyError(f"{variable}={root}: not a folder; point it at a folder (it is created if missing) or unset it")


def refuse_small_dataset(config, config_path: Path) -> None:
    """Refuse, before any stage, a ``dataset.examples`` too small to give every preference of
    every split an example (one line naming the key and the smallest size that does)."""
    from ..data.dataset import dataset_size_problem
    from ..planning.preferences import preference_space

    problem = dataset_size_problem(preference_space(config), config)
    if problem is not None:
        raise PrefstudyError(f"{config_path}: {problem}")


def refuse_unsupported_precision(config, config_path: Path) -> None:
    """Refuse, before any stage, ``training.precision: bf16`` on a machine without native bf16
    (torch is imported only then)."""
    if config.training.precision == "fp32":
        return
    from ..learning.train import check_precision

    try:
        check_precision(config.training)
    except PrefstudyError as error:
        raise PrefstudyError(f"{config_path}: {error}") from None


def _run_stage(config, spec, config_path: Path, runs_dir: Path, force: bool, cell_timeout_s: int | None, done: list[str]) -> None:
    """Run the stale variants of one stage, ``training.parallel`` at a time for models."""
    todo = stale_variants(config, spec, config_path, runs_dir, force, cell_timeout_s)
    workers = config.training.parallel if spec.variants else 1
    running: list[Child] = []
    failed: list[str] = []
    try:
        while todo or running:
            while todo and len(running) < workers and not failed:
                label, variant, args = todo.pop(0)
                print(f"[{spec.number}] {label}: running {spec.notebook}", flush=True)
                running.append(Child(label, variant, args, force))
            time.sleep(0.1)
            for child in [c for c in running if c.process.poll() is not None]:
                running.remove(child)
                for line in repeated_lines(child.output, child.log):  # what the notebook said that the runner must say too
                    print(f"[{spec.number}] {child.label}: {line}", flush=True)
                finished, notes = stage_outcome(config, spec.id, child.variant) if child.process.returncode == 0 else (False, [])
                if finished:
                    done.append(child.label)
                    print(f"[{spec.number}] {child.label}: done in {time.perf_counter() - child.started:.1f} s"
                          f"{resumed_note(child.output, child.log)}", flush=True)
                    for note in notes:
                        print(f"[{spec.number}] {child.label}: {note}", flush=True)
                elif child.process.returncode == 0:
                    failed.append(missing_artifacts(config, spec))
                else:
                    failed.append(child.error())
            if failed and not running:
                todo.clear()
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the cleanup short
        stop_children(running)
        raise
    if failed:
        raise PrefstudyError(failed[0] + (f" (and {len(failed) - 1} more failures)" if len(failed) > 1 else ""))


def run_chain(config_path: Path, start: str | None, stop: str | None, force: bool, publish_after: bool,
              runs_root: Path, cell_timeout_s: int | None, run_models=None) -> None:
    """Run a range of the chain; ``run_models`` (same signature as ``_run_stage``) runs the
    stage with one notebook per model instead (the Ray sweep)."""
    config = load_config(config_path)
    stages = _select(start, stop)
    runs_dir = runs_root / config.name
    # the notebooks run in the project root: hand them a path that holds there
    resolved = Path(config_path).resolve()
    config_path = resolved.relative_to(PROJECT_ROOT) if resolved.is_relative_to(PROJECT_ROOT) else resolved
    done: list[str] = []
    check_roots()
    refuse_small_dataset(config, config_path)
    refuse_unsupported_precision(config, config_path)
    # --from N: every stage before N must be fresh for this config, or N would be built on
    # another version's data
    problem = stale_problem(config, [s for s in STAGES if s.number < stages[0].number], str(config_path))
    if problem is not None:
        raise PrefstudyError(problem)
    lock = RunLock(config.name, config_path)
    try:
        for spec in stages:
            if has_work(config, spec, runs_dir, force):
                lock.acquire()
            runner = run_models if spec.variants and run_models is not None else _run_stage
            runner(config, spec, Path(config_path), runs_dir, force, cell_timeout_s, done)
    except KeyboardInterrupt:
        print(f"interrupted: {len(done)} notebook(s) finished this run ({', '.join(done) or 'none'}); "
              f"resume with: python -m prefstudy {'run' if run_models is None else 'sweep'} --config {config_path}", file=sys.stderr, flush=True)
        raise SystemExit(_interrupted_status()) from None
    finally:
        lock.release()
    if publish_after:
        publish(runs_dir, stages)
    print(f"results: executed notebooks in {runs_dir}/, artifacts in {data_root() / config.name}/, "
          f"figures in {figures_root() / config.name}/")


_TERMINATED = False  # set when SIGTERM, not Ctrl-C, interrupted the run


def terminate_as_interrupt(signum: int, frame: object) -> None:
    """SIGTERM (a scheduler, ``timeout``, ``kill``) takes the Ctrl-C path: children stopped,
    one line saying how to resume; exit status 143."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    global _TERMINATED
    _TERMINATED = True
    raise KeyboardInterrupt


def _interrupted_status() -> int:
    return 143 if _TERMINATED else 130
