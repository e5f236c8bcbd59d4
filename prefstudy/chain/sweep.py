"""The training sweep on Ray: notebook 05, one Ray task per model, the rest of the chain as usual.

``python -m prefstudy sweep --config configs/X.yaml [--address HEAD:6379]``

Each task executes notebook 05 for one model through papermill (``python -m prefstudy
execute``, as the plain runner does), into the same ``data/<config>/05_train_model/<model>/``
folder, with the same checkpoints and resumption; so notebook 06 and the manifests are those
of the plain runner. Without ``--address`` Ray starts embedded on this machine with
``training.parallel x training.threads`` CPUs; with it the sweep joins a running cluster. Each
task asks for ``training.threads`` CPUs, and for one GPU under ``training.device: cuda``.

On a cluster every node needs the project at the same path, the same environment
(``make env``), and the data and figures folders on a shared file system.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import time
from pathlib import Path

from ..core.artifacts import DATA_ROOT_ENV, FIGURES_ROOT_ENV, PROJECT_ROOT, data_root, figures_root
from ..core.errors import PrefstudyError
from ..core.lifetime import OWNER_ENV, owner_alive, owner_identity
from .stages import is_fresh

CANCEL_WAIT_S = 10.0  # how long cancelled tasks get to stop their notebooks (runner.STOP_GRACE_S, and some)
# A task's notebook writes under the driver's run lock: a task on the driver's node watches the
# driver and kills its notebook within POLL_S (and the kill) of the driver's death, where Ray's
# own clean-up of a dead driver's workers takes seconds; and its writes check the driver too
# (core.lifetime.OWNER_ENV), for a machine too busy to run the watch in time.
POLL_S = 0.1


def execute_task(args: list[str], env: dict[str, str], root: str) -> tuple[int, str, float]:
    """A Ray task: ``python -m prefstudy execute ARGS`` in a child process on this node.

    Returns:
        The exit status, the child's last ``error:`` line (empty when it succeeded), and the
        seconds it ran.
    """
    from .children import execute_error, kill_trees, start_execute, stop_trees

    host = socket.gethostname()
    for path in (root, env[DATA_ROOT_ENV]):
        if not Path(path).is_dir():
            return 2, f"node {host}: {path} does not exist there; each node needs the project and the data at the same path", 0.0
    started = time.perf_counter()
    process, log = start_execute(args, {**os.environ, **env}, root)
    driver = env.get(OWNER_ENV, "")
    try:
        # ray.cancel interrupts this thread between bytecodes, not inside a blocking wait: poll
        while process.poll() is None:
            time.sleep(POLL_S)
            if not owner_alive(driver):  # the driver was killed: its lock is gone, so write no more
                kill_trees([process.pid])
                process.wait()
                return 1, "the sweep's driver died; its notebook was killed", time.perf_counter() - started
    except KeyboardInterrupt:  # ray.cancel: stop the notebook and its kernel before giving up the worker
        (stop_trees if owner_alive(driver) else kill_trees)([process.pid])  # no clean-up writes for a dead driver
        process.wait()
        raise
    error = "" if process.returncode == 0 else execute_error(log, process.returncode)
    return process.returncode, error, time.perf_counter() - started


def connect(config, address: str | None) -> str:
    """Start Ray embedded (no address) or join a cluster; returns where, in words."""
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.ERROR}
    # ray.init installs its own SIGTERM handler (it logs a stack and exits 1): keep the runner's
    handler = signal.getsignal(signal.SIGTERM)
    if address is None:
        cpus = config.training.parallel * config.training.threads
        gpus = None if config.training.device == "cuda" else 0  # None: Ray counts this machine's GPUs
        ray.init(num_cpus=cpus, num_gpus=gpus, **quiet)
        where = f"embedded Ray, {cpus} CPUs"
    else:
        try:
            ray.init(address=address, **quiet)
        except (ConnectionError, ValueError, RuntimeError) as error:
            raise PrefstudyError(f"--address {address}: cannot join a Ray cluster there ({error}); "
                                 "start one with: ray start --head") from None
        where = f"Ray cluster at {address}"
    signal.signal(signal.SIGTERM, handler)
    resources = ray.cluster_resources()
    if config.training.device == "cuda" and resources.get("GPU", 0) < 1:
        ray.shutdown()
        raise PrefstudyError(f"configs/{config.name}.yaml: training.device is cuda but the {where} has no GPU; "
                             "use device: cpu or a cluster with GPU nodes")
    if resources.get("CPU", 0) < config.training.threads:
        ray.shutdown()
        raise PrefstudyError(f"configs/{config.name}.yaml: training.threads is {config.training.threads} but the "
                             f"{where} has {resources.get('CPU', 0):g} CPUs; lower it or add nodes")
    return where


def ray_stage(config, spec, config_path: Path, runs_dir: Path, force: bool, cell_timeout_s: int | None, done: list[str],
              address: str | None = None) -> None:
    """Run the stale models of stage 05 as Ray tasks (in place of the runner's ``_run_stage``).

    Every task runs to its end: a failed one is reported by model with its notebook's error,
    after the others finished. Ctrl-C cancels the tasks (their notebooks are interrupted and
    their checkpoints kept), so the next sweep resumes.
    """
    import ray

    from .children import resumed_note
    from .pending import missing_artifacts, stale_variants

    todo = stale_variants(config, spec, config_path, runs_dir, force, cell_timeout_s)
    total = len(config.training.models)
    finished = total - len(todo)
    if not todo:
        return
    where = connect(config, address)
    print(f"[{spec.number}] sweep: {len(todo)} training task(s) on {where}; {finished} of {total} up to date", flush=True)
    env = {DATA_ROOT_ENV: str(data_root()), FIGURES_ROOT_ENV: str(figures_root()),
           "MPLBACKEND": os.environ.get("MPLBACKEND", "agg"), OWNER_ENV: owner_identity()}
    task = ray.remote(execute_task).options(num_cpus=config.training.threads,
                                            num_gpus=1 if config.training.device == "cuda" else 0, max_retries=0)
    labels = {task.remote(args, env, str(PROJECT_ROOT)): (label, variant) for label, variant, args in todo}
    pending = list(labels)
    failed: list[str] = []
    try:
        while pending:
            # with a timeout, so that Ctrl-C is seen while tasks run (a blocking wait defers it)
            ready, pending = ray.wait(pending, num_returns=1, timeout=0.5)
            if not ready:
                continue
            label, variant = labels[ready[0]]
            try:
                status, error, seconds = ray.get(ready[0])
            except ray.exceptions.RayError as failure:  # the worker itself died (killed, out of memory)
                status, error, seconds = 1, f"the Ray task failed ({type(failure).__name__})", 0.0
            finished += 1
            if status == 0 and not is_fresh(config, spec.id, variant):
                status, error = 1, missing_artifacts(config, spec)
            if status == 0:
                done.append(label)
                output = next(Path(args[1]) for name, _, args in todo if name == label)
                print(f"[{spec.number}] {label}: done in {seconds:.1f} s{resumed_note(output)} ({finished}/{total} tasks done)",
                      flush=True)
            else:
                failed.append(f"{variant}: {error}")
                print(f"[{spec.number}] {label}: FAILED: {error} ({finished}/{total} tasks done)", flush=True)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the cleanup short
        for ref in pending:
            ray.cancel(ref)
        ray.wait(pending, num_returns=len(pending), timeout=CANCEL_WAIT_S)
        raise
    finally:
        ray.shutdown()
    if failed:
        raise PrefstudyError(f"{len(failed)} of {len(todo)} training task(s) failed: " + "; ".join(failed))
