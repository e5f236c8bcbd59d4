"""The page server as ``make session`` runs it: the session's storyboards drawn ahead
(:func:`draw_page_storyboards`), one model process shared by every kernel
(:mod:`prefstudy.session.model_server`), and Voilà serving notebook 09 with a pool of kernels
started ahead (:func:`page_server`). The benchmark and the browser tests start it the same way.

The server lives and dies as one: Voilà and the model process die with the process that
started them, however it ends (Linux's parent-death signal; Voilà's kernels end with Voilà);
a model process that ends is started again (:class:`ModelWatch`); the page folder (the model
process's socket) of a server that was killed is removed by the next one; and Voilà serves the
port asked for or none (a busy port is refused up front, and Voilà never moves to another).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import PrefstudyError
from .model_server import ADDRESS_ENV, KEY_ENV, new_key

VOILA_START_S = 120  # Voilà's own start, on a busy machine
PAGE_FOLDER_PREFIX = "prefstudy-page-"  # + the serving process's PID: tempfile's folder of the model process's socket
UNNAMED_GRACE_S = 600  # a page folder without a PID (an older version's) is judged by its socket after this
RESTARTS = 3  # model processes started again within RESTART_WINDOW_S before the page server gives up
RESTART_WINDOW_S = 60.0
# Voilà started through this: it is killed when the process that started it dies (the signal
# survives exec), whatever kills that process, SIGKILL included.
# The page's Voilà template (Voilà's lab template without its CDN requests), found by Voilà on JUPYTER_PATH.
PAGE_TEMPLATE = "prefstudy"
TEMPLATE_ROOT = Path(__file__).resolve().parent / "voila_template"
DIE_WITH_PARENT_EXEC = ("import os, sys; from prefstudy.core.lifetime import die_with_parent; "
                        "die_with_parent(int(sys.argv[1])); os.execvp(sys.argv[2], sys.argv[2:])")


def draw_page_storyboards(config: str | Path, episode: int, workers: int | None = None) -> tuple[int, int]:
    """Draw, into the study's storyboard cache, every storyboard the page can show for
    ``episode`` (:func:`~prefstudy.session.drawings.page_storyboards`) that it lacks; returns
    (drawn, shown): how many queries had to be drawn, of how many the page can show."""
    from .chooser import example_pair
    from .drawings import page_storyboards, predraw_storyboards
    from .material import page_inputs, storyboard_cache

    study, pool, candidates = page_inputs(str(config))
    shown = page_storyboards(pool, candidates, episode, example_pair(candidates, episode))
    return predraw_storyboards(pool, shown, storyboard_cache(study), workers), len(set(shown))


def port_in_use(port: int) -> bool:
    """Whether another listener holds 127.0.0.1:``port`` (a port left in TIME_WAIT is free, as
    Voilà binds it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False


def _listens(pid: int, port: int) -> bool:
    """Whether process ``pid`` itself listens on TCP ``port``."""
    import psutil

    try:
        return any(c.status == psutil.CONN_LISTEN and c.laddr and c.laddr.port == port
                   for c in psutil.Process(pid).net_connections(kind="tcp"))
    except psutil.Error:
        return False


def _wait_until_serving(port: int, server: subprocess.Popen, timeout_s: float) -> None:
    """Until Voilà itself listens on ``port`` (another listener there is not Voilà)."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if server.poll() is not None:
            raise PrefstudyError(f"the page server (Voilà) exited with code {server.returncode} before serving port {port}")
        if _listens(server.pid, port):
            return
        time.sleep(0.3)
    raise PrefstudyError(f"the page server (Voilà) did not listen on port {port} within {timeout_s:.0f} s")


def _folder_alive(folder: Path) -> bool:
    """Whether the page server that made ``folder`` still runs: its PID (in the name) is a live
    process; for a folder named otherwise (an older version's), its model socket still accepts,
    or it is too young to tell."""
    import psutil

    found = re.fullmatch(rf"{re.escape(PAGE_FOLDER_PREFIX)}(\d+)-.*", folder.name)
    if found:
        try:
            return psutil.Process(int(found.group(1))).status() != psutil.STATUS_ZOMBIE
        except psutil.Error:
            return False
    if time.time() - folder.stat().st_mtime < UNNAMED_GRACE_S:  # its server may be starting: no socket yet
        return True
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(1.0)
        try:
            probe.connect(str(folder / "models.sock"))
        except socket.timeout:
            return True  # a listener too busy to accept: alive
        except OSError:
            return False
    return True


def remove_dead_page_folders(parent: Path | None = None) -> list[Path]:
    """Remove the page folders in ``parent`` (default: tempfile's folder) whose page server has
    died (killed: it could not remove its own); returns them."""
    removed = []
    for folder in sorted(Path(parent or tempfile.gettempdir()).glob(f"{PAGE_FOLDER_PREFIX}*")):
        if folder.is_dir() and not folder.is_symlink() and not _folder_alive(folder):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


class ModelWatch:
    """The page server's model process, started again whenever it ends, until it has ended more
    than :data:`RESTARTS` times within :data:`RESTART_WINDOW_S`: then :attr:`failure` says why
    and ``give_up`` is called. It is started in the calling thread and watched by a thread of
    its own, which starts the replacements (each dies with that thread, as with this process).

    Args:
        command, env, output: the model process's command line, environment and output.
        give_up: called (on the watching thread) once the watch gives up.
        say: where a restart is told (default: this process's stderr).
    """

    def __init__(self, command: list[str], env: dict, output, give_up: Callable[[], None],
                 say: Callable[[str], None] | None = None) -> None:
        self._command, self._env, self._output, self._give_up = command, env, output, give_up
        self._say = say or (lambda line: print(line, file=sys.stderr, flush=True))
        self._lock = threading.Lock()
        self._stopping = False
        self.failure: str | None = None
        self.process = self._start()
        self._thread = threading.Thread(target=self._watch, daemon=True, name="model-watch")
        self._thread.start()

    def _start(self) -> subprocess.Popen:
        return subprocess.Popen(self._command, env=self._env, stdout=self._output, stderr=self._output)

    def _watch(self) -> None:
        ended: list[float] = []
        while True:
            code = self.process.wait()
            with self._lock:
                if self._stopping:
                    return
                now = time.monotonic()
                ended = [t for t in ended if now - t < RESTART_WINDOW_S] + [now]
                if len(ended) > RESTARTS:
                    self.failure = (f"the model process ended {len(ended)} times within {RESTART_WINDOW_S:.0f} s (last exit "
                                    f"code {code}); the page server stopped: see the lines above, then start it again")
                    break
                self._say(f"the model process ended (exit code {code}); starting it again")
                self.process = self._start()
        self._give_up()

    def stop(self) -> None:
        """Stop the model process, and the watch."""
        with self._lock:
            self._stopping = True
            _stop(self.process)
        self._thread.join(timeout=30)


def _stop(process: subprocess.Popen) -> None:
    process.terminate()
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:  # stopped (SIGSTOP), or stuck
        process.kill()
        process.wait()


def _server_environment(env: dict, folder: str) -> dict:
    """``env`` for Voilà and the model process: agg plots, the model server's socket in
    ``folder`` and a new key, this very package importable, and the page's template first on
    Jupyter's data path."""
    environment = {**env, "MPLBACKEND": "agg", ADDRESS_ENV: os.path.join(folder, "models.sock"), KEY_ENV: new_key()}
    environment["JUPYTER_PATH"] = os.pathsep.join(p for p in (str(TEMPLATE_ROOT), environment.get("JUPYTER_PATH", "")) if p)
    package_parent = str(Path(__file__).resolve().parents[2])
    environment["PYTHONPATH"] = os.pathsep.join(p for p in (package_parent, environment.get("PYTHONPATH", "")) if p)
    return environment


@dataclass(frozen=True)
class PageServer:
    """A running page server: Voilà (its kernels are its children) on :attr:`port`, and the
    shared model process, watched (:class:`ModelWatch`)."""

    voila: subprocess.Popen
    watch: ModelWatch
    port: int

    @property
    def models(self) -> subprocess.Popen:
        """The model process now (a new one after a restart)."""
        return self.watch.process

    @property
    def failure(self) -> str | None:
        """Why the page server stopped on its own (its model process could not be kept), or None."""
        return self.watch.failure

    def pids(self) -> tuple[int, int]:
        return self.voila.pid, self.models.pid


@contextlib.contextmanager
def page_server(notebook: Path, port: int, pool: int = 0, env: dict | None = None, cwd: Path | None = None,
                output=subprocess.DEVNULL, refill_s: float = 1.0) -> Iterator[PageServer]:
    """Voilà serving ``notebook`` on 127.0.0.1:``port``, with ``pool`` kernels started ahead (0:
    none) and one model process for all its kernels; both stop when the block ends, and die
    when this process dies. When the model process cannot be kept (:class:`ModelWatch`), Voilà
    is stopped and :attr:`PageServer.failure` says why. Start it in a thread that outlives the
    block (the processes die with the thread that started them).

    Args:
        notebook: the participants' notebook (:func:`~prefstudy.session.page.write_participant_notebook`).
        port: the port; one in use is refused (:class:`PrefstudyError`), and Voilà never moves to another.
        pool: kernels Voilà keeps started, each waiting for its visitor.
        env: the servers' environment (default: this process's), with ``MPLBACKEND=agg`` added.
        cwd: where Voilà runs (default: the project's root).
        output: where the servers' output goes.
        refill_s: seconds after a visitor takes a pre-started kernel before Voilà starts its replacement.

    Yields:
        The running server, once Voilà itself listens on ``port``.
    """
    from ..core.artifacts import PROJECT_ROOT

    if port_in_use(port):
        raise PrefstudyError(f"port {port} on 127.0.0.1 is in use (another page server?); stop what listens there, or give another --port")
    remove_dead_page_folders()
    folder = tempfile.mkdtemp(prefix=f"{PAGE_FOLDER_PREFIX}{os.getpid()}-")
    environment = _server_environment(os.environ if env is None else env, folder)
    preheat = ["--preheat_kernel=True", f"--pool_size={pool}", f"--VoilaKernelManager.fill_delay={refill_s:g}"] if pool > 0 else []
    voila = shutil.which("voila", path=str(Path(sys.executable).parent)) or "voila"
    server: subprocess.Popen | None = None

    def give_up() -> None:
        if server is not None:
            server.terminate()

    watch = ModelWatch([sys.executable, "-c", "import os; from prefstudy.session.model_server import serve_models; "
                        f"serve_models(os.environ[{ADDRESS_ENV!r}], os.environ[{KEY_ENV!r}], {os.getpid()})"],
                       environment, output, give_up)
    try:
        server = subprocess.Popen([sys.executable, "-c", DIE_WITH_PARENT_EXEC, str(os.getpid()), voila, str(notebook), "--no-browser",
                                   f"--port={port}", "--Voila.port_retries=0", "--Voila.ip=127.0.0.1", f"--template={PAGE_TEMPLATE}", *preheat,
                                   "--MappingKernelManager.cull_idle_timeout=600", "--MappingKernelManager.cull_interval=60"],
                                  cwd=cwd or PROJECT_ROOT, env=environment, stdout=output, stderr=output)
        if watch.failure is not None:  # it gave up before Voilà started
            server.terminate()
        try:
            _wait_until_serving(port, server, VOILA_START_S)
        except PrefstudyError:
            if watch.failure is None:
                raise
            raise PrefstudyError(watch.failure) from None
        yield PageServer(server, watch, port)
    finally:
        if server is not None:
            _stop(server)
        watch.stop()
        shutil.rmtree(folder, ignore_errors=True)
