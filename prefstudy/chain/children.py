"""The runner's children: one ``python -m prefstudy execute`` process per notebook, each in a
session of its own (so that Ctrl-C reaches the runner alone), and how they are stopped."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import IO

from ..core.artifacts import FORCE_ENV, PROJECT_ROOT

RUNNER_ENV = "PREFSTUDY_RUNNER_PID"  # an execute child's parent, which it dies with
# "1" in the children of ``run --force``: their notebooks compute again what they would read from a
# cache (stage 02 plans every problem again: :func:`prefstudy.planning.pool.forced`)
STOP_GRACE_S = 4.0  # how long interrupted kernels get to clean up before they are killed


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


RESUMED = re.compile(r"resumed at step (\d+)")  # what train_one prints when it resumes from a checkpoint
# what train_one prints when it drops a checkpoint of another run (other code, data or settings)
FOREIGN_CHECKPOINT = re.compile(r"written by another run \(code, data or settings differ\): training from the start")
# lines of a notebook's outputs that the runner repeats in its own output, each on its own line:
# a planner-cache entry discarded by the plan check (prefstudy.planning.pool.plan_pool)
REPEATED = re.compile(r"^.*: its cached plans fail the plan check .*$", re.MULTILINE)


def output_texts(executed: Path, log: IO[str] | None = None) -> list[str]:
    """What a notebook printed: the text of every output of its executed copy (a missing or
    unreadable copy has none), then the child's log."""
    texts = []
    try:
        cells = json.loads(Path(executed).read_text()).get("cells", [])
    except (OSError, ValueError):
        cells = []
    for cell in cells:
        for output in cell.get("outputs", []):
            text = output.get("text") or output.get("data", {}).get("text/plain") or ""
            texts.append("".join(text) if isinstance(text, list) else str(text))
    if log is not None:
        log.seek(0)
        texts.append(log.read())
    return texts


def resumed_step(executed: Path, log: IO[str] | None = None) -> int | None:
    """The step a training notebook resumed at ("resumed at step N" in its executed copy's
    outputs or in the child's log, the last such line), or None when it started afresh."""
    found = [int(m) for text in output_texts(executed, log) for m in RESUMED.findall(text)]
    return found[-1] if found else None


def resumed_note(executed: Path, log: IO[str] | None = None) -> str:
    """For a progress line: `` (resumed from step N)`` when the training resumed, ``checkpoint from
    other code: retraining`` when it dropped a checkpoint of another run, both, or nothing."""
    texts = output_texts(executed, log)
    found = [int(m) for text in texts for m in RESUMED.findall(text)]
    parts = [*(["checkpoint from other code: retraining"] if any(FOREIGN_CHECKPOINT.search(t) for t in texts) else []),
             *([f"resumed from step {found[-1]}"] if found else [])]
    return f" ({'; '.join(parts)})" if parts else ""


def repeated_lines(executed: Path, log: IO[str] | None = None) -> list[str]:
    """The lines of a notebook's outputs that the runner repeats (:data:`REPEATED`), each once, in order."""
    return list(dict.fromkeys(line.strip() for text in output_texts(executed, log) for line in REPEATED.findall(text)))


class Child:
    """One notebook executing in a child process (its own session)."""

    def __init__(self, label: str, variant: str | None, args: list[str], force: bool = False) -> None:
        self.label = label
        self.variant = variant
        self.output = Path(args[1])  # the executed copy
        self.started = time.perf_counter()
        env = {k: v for k, v in os.environ.items() if k != FORCE_ENV}
        self.process, self.log = start_execute(args, {**env, FORCE_ENV: "1"} if force else env)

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
    _each(processes, lambda p: p.send_signal(signal.SIGINT))
    _, alive = psutil.wait_procs(processes, timeout=STOP_GRACE_S)
    _each(alive, lambda p: p.kill())
    psutil.wait_procs(alive, timeout=2)


def kill_trees(pids: list[int]) -> None:
    """SIGKILL every process of these trees at once (no clean-up: nothing may write any more)."""
    import psutil

    processes = [p for pid in pids for p in _descendants(pid)]
    _each(processes, lambda p: p.kill())
    psutil.wait_procs(processes, timeout=2)


def _each(processes: list, act) -> None:
    """``act(process)`` on each process that still exists."""
    import psutil

    for p in processes:
        try:
            act(p)
        except psutil.NoSuchProcess:
            pass


def stop_children(children: list[Child]) -> None:
    stop_trees([c.process.pid for c in children])
    for c in children:
        c.process.wait()
