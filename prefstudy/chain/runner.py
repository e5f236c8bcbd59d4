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

import argparse
import copy
import fcntl
import functools
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO

from .artifacts import DATA_ROOT_ENV, FIGURES_ROOT_ENV, PROJECT_ROOT, data_root, figures_root
from .config import load_config
from .errors import PrefstudyError
from .lifetime import PARENT_ENV, die_with_parent
from .stages import STAGES, is_fresh, stale_problem, upstream_problem, variant_names

NOTEBOOKS = PROJECT_ROOT / "notebooks"
RUNS_ROOT = PROJECT_ROOT / "runs"
KERNEL_START_TRIES = 3  # a kernel that fails to start (jupyter_client's two messages below) is started again
KERNEL_START_FAILURES = ("Kernel died before replying to kernel_info", "Kernel didn't respond in")
RUNNER_ENV = "PREFSTUDY_RUNNER_PID"  # an execute child's parent, which it dies with
STOP_GRACE_S = 4.0  # how long interrupted kernels get to clean up before they are killed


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


def execute_stage(notebook: Path, output: Path, config_path: Path, cell_timeout_s: int, extra: dict | None = None) -> None:
    """Run one notebook with papermill (cwd: the project root)."""
    import papermill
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
        except RuntimeError as error:
            # kernels started at the same moment by several processes can race for a TCP port, or
            # miss the start-up timeout on a loaded machine; nothing of the notebook has run yet
            if not any(failure in str(error) for failure in KERNEL_START_FAILURES) or attempt == KERNEL_START_TRIES - 1:
                raise PrefstudyError(f"{notebook.name}: the kernel did not start ({error}) (executed copy: {output})") from None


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


def default_variant(spec) -> str | None:
    """The model a variant notebook's own parameters cell names (what the committed copy shows)."""
    if not spec.variants:
        return None
    cells = json.loads((NOTEBOOKS / spec.notebook).read_text())["cells"]
    source = "".join(next(c for c in cells if "parameters" in c["metadata"].get("tags", []))["source"])
    return source.split('model: str = "')[1].split('"')[0]


def publish(runs_dir: Path, stages: list) -> None:
    """Copy the executed notebooks back to ``notebooks/`` as a set: all are checked and written
    beside their targets first, then renamed over them with Ctrl-C and SIGTERM held back, so
    that an interruption leaves ``notebooks/`` all old (and says so) or all new."""
    staged: list[tuple[Path, Path]] = []
    renamed = False
    try:
        for spec in stages:
            executed = runs_dir / executed_name(spec, default_variant(spec))
            if not executed.is_file():
                raise PrefstudyError(f"{executed}: no executed notebook to publish; run without --publish first")
            if not executed_ok(executed):
                raise PrefstudyError(f"{executed}: its execution failed; fix the error and run again before --publish")
            target = NOTEBOOKS / spec.notebook
            temporary = target.with_name(f".{target.name}.publishing")
            temporary.write_text(json.dumps(publishable(json.loads(executed.read_text())), indent=1, ensure_ascii=False) + "\n")
            staged.append((temporary, target))
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for temporary, target in staged:
                os.replace(temporary, target)
            renamed = True
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)  # a held Ctrl-C arrives here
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


def start_execute(args: list[str], env: dict[str, str] | None = None, cwd: Path | str = PROJECT_ROOT) -> tuple[subprocess.Popen, IO[str]]:
    """``python -m prefstudy execute ARGS`` in a child process of its own session, its stderr
    in a temporary file (a file, not a pipe: a chatty notebook cannot block on it)."""
    log = tempfile.TemporaryFile(mode="w+")
    env = {**(os.environ if env is None else env), RUNNER_ENV: str(os.getpid())}
    process = subprocess.Popen([sys.executable, "-m", "prefstudy", "execute", *args], cwd=cwd, env=env,
                               stdout=subprocess.DEVNULL, stderr=log, start_new_session=True)
    return process, log


def execute_error(log: IO[str], returncode: int) -> str:
    """What a finished ``execute`` child reports: its last ``error:`` line; without one (a
    kernel that died, say) its exit status and the last line it wrote."""
    log.seek(0)
    lines = [line.strip() for line in log if line.strip()]
    errors = [line[len("error: "):] for line in lines if line.startswith("error: ")]
    if errors:
        return errors[-1]
    return f"exited with status {returncode}" + (f" ({lines[-1][:300]})" if lines else "")


class Child:
    """One notebook executing in a child process (its own session)."""

    def __init__(self, label: str, variant: str | None, args: list[str]) -> None:
        self.label = label
        self.variant = variant
        self.started = time.perf_counter()
        self.process, self.log = start_execute(args)

    def error(self) -> str:
        return execute_error(self.log, self.process.returncode)


def _descendants(pid: int) -> list:
    import psutil

    try:
        parent = psutil.Process(pid)
        return [parent, *parent.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def stop_trees(pids: list[int]) -> None:
    """Interrupt every process of these trees (kernels and planners included: the kernels run
    their cleanup on KeyboardInterrupt), then kill whatever is left after a grace period."""
    import psutil

    processes = [p for pid in pids for p in _descendants(pid)]
    for p in processes:
        try:
            p.send_signal(signal.SIGINT)
        except psutil.NoSuchProcess:
            pass
    _, alive = psutil.wait_procs(processes, timeout=STOP_GRACE_S)
    for p in alive:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(alive, timeout=2)


def stop_children(children: list[Child]) -> None:
    stop_trees([c.process.pid for c in children])
    for c in children:
        c.process.wait()


def has_work(config, spec, runs_dir: Path, force: bool) -> bool:
    """Whether some variant of the stage will run (so that the data folder will be written)."""
    return force or not all(is_fresh(config, spec.id, v) and executed_ok(runs_dir / executed_name(spec, v))
                            for v in variant_names(config, spec))


def stale_variants(config, spec, config_path: Path, runs_dir: Path, force: bool, cell_timeout_s: int) -> list[tuple]:
    """(label, variant, ``execute`` arguments) of each variant of a stage to run, after
    checking that its upstream is intact; fresh ones are reported as skipped."""
    todo = []
    for variant in variant_names(config, spec):
        label = spec.name if variant is None else f"{spec.name} {variant}"
        output = runs_dir / executed_name(spec, variant)
        if not force and is_fresh(config, spec.id, variant) and executed_ok(output):
            print(f"[{spec.number}] {label}: up to date, skipped", flush=True)
            continue
        args = [str(NOTEBOOKS / spec.notebook), str(output), str(config_path), str(cell_timeout_s)]
        todo.append((label, variant, args + ([variant] if variant else [])))
    problem = upstream_problem(config, spec) if todo else None
    if problem is not None:
        raise PrefstudyError(problem)
    return todo


def missing_artifacts(config, spec) -> str:
    return f"{spec.notebook}: finished without recording its artifacts ({data_root() / config.name / spec.id}/manifest.json)"


def _run_stage(config, spec, config_path: Path, runs_dir: Path, force: bool, cell_timeout_s: int, done: list[str]) -> None:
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
                running.append(Child(label, variant, args))
            time.sleep(0.1)
            for child in [c for c in running if c.process.poll() is not None]:
                running.remove(child)
                if child.process.returncode == 0 and is_fresh(config, spec.id, child.variant):
                    done.append(child.label)
                    print(f"[{spec.number}] {child.label}: done in {time.perf_counter() - child.started:.1f} s", flush=True)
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
              runs_root: Path, cell_timeout_s: int, run_models=None) -> None:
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m prefstudy")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="execute the notebook chain with papermill")
    sweep = sub.add_parser("sweep", help="the same, with the training runs as tasks of Ray (embedded, or a cluster)")
    for parser_ in (run, sweep):
        parser_.add_argument("--config", required=True, type=Path)
        parser_.add_argument("--from", dest="start")
        parser_.add_argument("--to", dest="stop")
        parser_.add_argument("--force", action="store_true", help="rerun stages even when their artifacts are fresh")
        parser_.add_argument("--publish", action="store_true", help="copy the executed notebooks back to notebooks/")
        parser_.add_argument("--runs-dir", type=Path, default=RUNS_ROOT,
                             help="where executed notebooks go (default: runs/ at the project root)")
        parser_.add_argument("--cell-timeout", type=int, default=1800, help="seconds a notebook cell may run")
    sweep.add_argument("--address", help="join this Ray cluster (e.g. HEAD:6379) instead of starting Ray on this machine")
    execute = sub.add_parser("execute", help="(internal) execute one notebook; the runner's child process")
    execute.add_argument("notebook", type=Path)
    execute.add_argument("output", type=Path)
    execute.add_argument("config", type=Path)
    execute.add_argument("timeout", type=int)
    execute.add_argument("model", nargs="?")
    args = parser.parse_args(argv)
    try:
        if args.command == "execute":
            die_with_parent(int(os.environ.get(RUNNER_ENV, "0")) or None)  # the runner's pid
            os.environ[PARENT_ENV] = str(os.getpid())  # the kernel dies with this process in turn
            execute_stage(args.notebook, args.output, args.config, args.timeout, None if args.model is None else {"model": args.model})
        else:
            signal.signal(signal.SIGTERM, terminate_as_interrupt)
            run_models = None
            if args.command == "sweep":
                from .sweep import ray_stage

                run_models = functools.partial(ray_stage, address=args.address)
            run_chain(args.config, args.start, args.stop, args.force, args.publish, args.runs_dir, args.cell_timeout, run_models)
    except PrefstudyError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted_status()
    return 0
