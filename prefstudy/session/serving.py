"""The page server as ``make session`` runs it: the session's storyboards drawn ahead
(:func:`draw_page_storyboards`), one model process shared by every kernel
(:mod:`prefstudy.session.model_server`), and Voilà serving notebook 09 with a pool of kernels
started ahead (:func:`page_server`). The benchmark and the browser tests start it the same way.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import PrefstudyError
from .model_server import ADDRESS_ENV, KEY_ENV, new_key

VOILA_START_S = 120  # Voilà's own start, on a busy machine


def draw_page_storyboards(config: str | Path, episode: int, workers: int | None = None) -> tuple[int, int]:
    """Draw, into the study's storyboard cache, every storyboard the page can show for
    ``episode`` (:func:`~prefstudy.session.drawings.page_storyboards`) that it lacks; returns
    (drawn, shown): how many queries had to be drawn, of how many the page can show."""
    from .drawings import page_storyboards, predraw_storyboards
    from .material import page_inputs, storyboard_cache
    from .page import example_pair

    study, pool, candidates = page_inputs(str(config))
    shown = page_storyboards(pool, candidates, episode, example_pair(candidates, episode))
    return predraw_storyboards(pool, shown, storyboard_cache(study), workers), len(set(shown))


def _wait_until_serving(port: int, server: subprocess.Popen, timeout_s: float) -> None:
    """Until Voilà accepts connections on ``port`` (a request would start a kernel, or log a refusal)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if server.poll() is not None:
            raise PrefstudyError(f"the page server (Voilà) exited with code {server.returncode} before serving port {port}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=2).close()
            return
        except OSError:
            time.sleep(0.3)
    raise PrefstudyError(f"the page server (Voilà) did not listen on port {port} within {timeout_s:.0f} s")


@dataclass(frozen=True)
class PageServer:
    """A running page server: Voilà (its kernels are its children) and the shared model process."""

    voila: subprocess.Popen
    models: subprocess.Popen

    def pids(self) -> tuple[int, int]:
        return self.voila.pid, self.models.pid


@contextlib.contextmanager
def page_server(notebook: Path, port: int, pool: int = 0, env: dict | None = None, cwd: Path | None = None,
                output=subprocess.DEVNULL, refill_s: float = 1.0) -> Iterator[PageServer]:
    """Voilà serving ``notebook`` on 127.0.0.1:``port``, with ``pool`` kernels started ahead (0:
    none) and one model process for all its kernels; both stop when the block ends (and the
    model process when this process dies).

    Args:
        notebook: the participants' notebook (:func:`~prefstudy.session.page.write_participant_notebook`).
        port: the port. pool: kernels Voilà keeps started, each waiting for its visitor.
        env: the servers' environment (default: this process's), with ``MPLBACKEND=agg`` added.
        cwd: where Voilà runs (default: the project's root, where ``?config=`` paths start).
        output: where the servers' output goes.
        refill_s: seconds after a visitor takes a pre-started kernel before Voilà starts its replacement.

    Yields:
        The two processes, once Voilà answers.
    """
    from ..core.artifacts import PROJECT_ROOT

    folder = tempfile.mkdtemp(prefix="prefstudy-page-")
    environment = {**(os.environ if env is None else env), "MPLBACKEND": "agg",
                   ADDRESS_ENV: os.path.join(folder, "models.sock"), KEY_ENV: new_key()}
    package_parent = str(Path(__file__).resolve().parents[2])
    environment["PYTHONPATH"] = os.pathsep.join(p for p in (package_parent, environment.get("PYTHONPATH", "")) if p)
    models = subprocess.Popen([sys.executable, "-c", "import os; from prefstudy.session.model_server import serve_models; "
                               f"serve_models(os.environ[{ADDRESS_ENV!r}], os.environ[{KEY_ENV!r}], {os.getpid()})"],
                              env=environment, stdout=output, stderr=output)
    preheat = ["--preheat_kernel=True", f"--pool_size={pool}", f"--VoilaKernelManager.fill_delay={refill_s:g}"] if pool > 0 else []
    voila = shutil.which("voila", path=str(Path(sys.executable).parent)) or "voila"
    server = subprocess.Popen([voila, str(notebook), "--no-browser", f"--port={port}", "--Voila.ip=127.0.0.1", *preheat,
                               "--MappingKernelManager.cull_idle_timeout=600", "--MappingKernelManager.cull_interval=60"],
                              cwd=cwd or PROJECT_ROOT, env=environment, stdout=output, stderr=output)
    try:
        _wait_until_serving(port, server, VOILA_START_S)
        yield PageServer(server, models)
    finally:
        for process in (server, models):
            process.terminate()
        for process in (server, models):
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
        shutil.rmtree(folder, ignore_errors=True)
