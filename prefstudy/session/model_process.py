"""The experimenter's learned model beside the page: its MAP after every answer, recorded in the
session file, and its marginals on the experimenter's panel. It runs outside the page's kernel,
which never imports torch: in the page server's one model process
(:mod:`prefstudy.session.model_server`), or, for a kernel started without one, in a child of
its own (:class:`ModelProcess`).

Whatever happens to the model, a participant's answer does not wait on it for long and is never
lost to it: every failure of the model's side (its load or prediction raising, its process gone
or stopped) is one :class:`ModelUnavailable` with a one-line reason, raised within
:data:`REPLY_S` of the request, and the page saves the answer without the model's guess.

Both ends speak the same protocol over a :class:`multiprocessing.connection.Connection`: the
kernel sends the pickled ``(load, args)`` call; the model answers ``(True, None)`` once loaded,
or ``(False, reason)``; then each ``(queries, choices)`` is answered ``(True, prediction)`` or
``(False, reason)``.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection, Pipe
from pathlib import Path

import numpy as np

from ..core.errors import ArtifactError

REPLY_S = 5.0  # a prediction takes milliseconds: a model silent this long is stopped or stuck
LOAD_S = 60.0  # torch's import and the model's load (about 3 s), from the page's start, on a busy machine
REASON_CHARS = 200  # a model's error can be pages long (or hold a tensor); the panel shows one line


class ModelUnavailable(ArtifactError):
    """The experimenter's model gave no prediction for this request: its load or its prediction
    failed, its process has ended or cannot be reached, or it did not answer in time. The message
    is one line; the page saves the participant's answer without the model's guess and shows
    the message on the experimenter's panel."""


def one_line(error: BaseException) -> str:
    """``error`` as at most :data:`REASON_CHARS` characters on one line: its type and the first
    line of its message."""
    lines = str(error).strip().splitlines()
    text = f"{type(error).__name__}: {lines[0]}" if lines else type(error).__name__
    return text if len(text) <= REASON_CHARS else text[:REASON_CHARS - 1] + "…"


def load_reply(call: bytes) -> tuple[Callable | None, tuple[bool, str | None]]:
    """On the model's side: the kernel's pickled ``(load, args)`` called, and the reply that
    says whether it worked: (predict, (True, None)) or (None, (False, reason))."""
    try:
        load, args = pickle.loads(call)  # a kernel's module the model's side cannot import fails here
        return load(*args), (True, None)
    except Exception as failure:  # noqa: BLE001 - whatever the load raises, the kernel gets one line
        return None, (False, f"the model did not load ({one_line(failure)})")


def predict_reply(predict: Callable, queries: np.ndarray, choices: np.ndarray) -> bytes:
    """On the model's side: the pickled reply to one request, (True, prediction) or (False,
    reason); a prediction that cannot be pickled is a reason too."""
    try:
        return pickle.dumps((True, predict(queries, choices)))
    except Exception as failure:  # noqa: BLE001 - whatever the model raises, the kernel gets one line
        return pickle.dumps((False, f"the model's prediction failed ({one_line(failure)})"))


class ModelLink:
    """The kernel's end of a model served elsewhere, called as ``predict(queries (1, l, 2),
    choices (1, l)) -> (name, marginals, preference id)``; every failure is a
    :class:`ModelUnavailable`.

    The connection is made on a thread (:meth:`_connect`, then the model's call and its load),
    so the page goes on meanwhile; a call waits for it until :data:`LOAD_S` after the start
    (a load is done long before a participant's first answer, unless it is stuck).
    Each request waits at most :data:`REPLY_S` for its reply; one that passed its deadline is
    read (and dropped) before the next is sent, and until it comes each call fails at once:
    a stopped model costs one participant one wait, not one per answer. A subclass with
    ``reconnects`` connects again after the connection is lost (the page server restarts its
    model process).

    Args:
        where: the model's place, in the words of the errors.
        call: the pickled ``(load, args)``; ``load(*args) -> predict`` is a module-level function.
    """

    reconnects = False

    def __init__(self, where: str, call: bytes) -> None:
        self.where, self._call = where, call
        self._lock = threading.Lock()  # one request at a time on the connection
        self._connection: Connection | None = None
        self._failure = f"{where} has not loaded the model yet"
        self._late_since: float | None = None  # when the request whose reply is overdue was sent
        self._retry = False  # the connection was lost, and the next call connects again
        self._wait_until = time.monotonic() + LOAD_S  # how long a call waits for the handover under way
        self._handover = self._start_handover()

    def _connect(self) -> Connection:
        """A connection to the model's side (on the handover thread)."""
        raise NotImplementedError

    def _ended(self) -> str:
        """Why the model is gone, once its connection is lost."""
        return f"{self.where} has ended"

    def _start_handover(self) -> threading.Thread:
        thread = threading.Thread(target=self._hand_over, args=(time.monotonic() + LOAD_S,), daemon=True, name="model-handover")
        thread.start()
        return thread

    def _hand_over(self, deadline: float) -> None:
        try:
            connection = self._connect()
        except Exception as failure:  # noqa: BLE001 - refused, no socket, wrong key: the model cannot be reached
            self._failure, self._retry = f"{self.where} cannot be reached ({one_line(failure)})", self.reconnects
            return
        try:
            connection.send_bytes(self._call)
            if not connection.poll(max(0.0, deadline - time.monotonic())):
                raise TimeoutError(f"not loaded within {LOAD_S:g} s")
            loaded, reason = connection.recv()
        except Exception as failure:  # noqa: BLE001 - it ended, or never loaded: this kernel has no model
            connection.close()
            self._failure, self._retry = f"{self.where} did not load the model ({one_line(failure)})", self.reconnects
            return
        if loaded:
            self._connection = connection
        else:
            connection.close()
            self._failure = f"{self.where}: {reason}"

    def ready(self, timeout: float) -> bool:
        """Wait up to ``timeout`` seconds for the connection; whether the model is there."""
        self._handover.join(timeout)
        return self._connection is not None

    def __call__(self, queries: np.ndarray, choices: np.ndarray):
        with self._lock:
            if self._connection is None and self._retry and not self._handover.is_alive():
                self._retry, self._wait_until = False, time.monotonic() + REPLY_S
                self._handover = self._start_handover()
            self._handover.join(max(0.0, self._wait_until - time.monotonic()))
            connection = self._connection
            if connection is None:
                raise ModelUnavailable(self._failure)
            try:
                ok, reply = self._request(connection, (queries, choices))
            except ModelUnavailable:
                raise
            except Exception:  # noqa: BLE001 - it ended (EOF, a reset), or its reply cannot be read
                connection.close()
                self._connection, self._late_since, self._retry = None, None, self.reconnects
                self._failure = self._ended()
                raise ModelUnavailable(self._failure) from None
        if not ok:
            raise ModelUnavailable(reply)
        return reply

    def _request(self, connection: Connection, message) -> tuple[bool, object]:
        if self._late_since is not None:
            if not connection.poll(0):
                raise ModelUnavailable(f"{self.where} has not answered for {time.monotonic() - self._late_since:.0f} s")
            connection.recv()  # the overdue reply, to a question already answered without it
            self._late_since = None
        connection.send(message)
        if not connection.poll(REPLY_S):
            self._late_since = time.monotonic() - REPLY_S
            raise ModelUnavailable(f"{self.where} did not answer within {REPLY_S:g} s")
        return connection.recv()

    def close(self) -> None:
        """Close this kernel's connection (waiting a moment for a handover under way)."""
        self._handover.join(REPLY_S)
        if self._connection is not None:
            self._connection.close()
            self._connection = None
            self._failure = f"{self.where} ended (closed by the page)"


class ModelProcess(ModelLink):
    """A predictor that lives in a child process: the page's kernel never imports torch, so
    the model loads on the other core while the page shows its first screen (a thread would
    hold the kernel's GIL for the 2-3 s of torch's import). The child is a plain ``python -c``
    (no re-import of the kernel's main module, as multiprocessing's spawn does) on one end of a
    socket pair, and it exits when this process closes its end or dies.

    Args:
        load: ``load(*args) -> predict``, a module-level function (the child imports it).
        args: its arguments, pickled to the child.
    """

    def __init__(self, load: Callable[..., Callable], *args) -> None:
        package_parent = str(Path(__file__).resolve().parents[2])  # the child imports this very package
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([package_parent, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
        self._end, theirs = Pipe()
        # Started here, not on the handover thread: the child dies with the thread that started it.
        self._process = subprocess.Popen(
            [sys.executable, "-c", f"from {__name__} import _serve_predictions; _serve_predictions({os.getpid()}, {theirs.fileno()})"],
            stdin=subprocess.DEVNULL, env=env, pass_fds=(theirs.fileno(),))
        theirs.close()
        # The pool is about 1 MB pickled: sending it blocks until the child (still starting) reads it.
        super().__init__("the experimenter's model process", pickle.dumps((load, args)))

    def _connect(self) -> Connection:
        return self._end

    def _ended(self) -> str:
        try:
            code = self._process.wait(timeout=1)
        except subprocess.TimeoutExpired:
            return f"{self.where} ended its connection"
        return f"{self.where} ended (exit code {code})"

    def close(self) -> None:
        """Stop the child: it exits when its end of the socket pair closes."""
        super().close()
        self._end.close()
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:  # stopped, or stuck in the model's code
            self._process.kill()
            self._process.wait()


def _serve_predictions(parent: int, fd: int) -> None:
    """The child's loop on the socket ``fd``: read ``(load, args)``, load, then answer each
    ``(queries, choices)`` until the parent closes its end or dies."""
    from ..core.lifetime import die_with_parent

    die_with_parent(parent)
    connection = Connection(fd)
    os.dup2(2, 1)  # whatever the model prints goes to stderr, never into the replies
    try:
        predict, loaded = load_reply(connection.recv_bytes())
        connection.send(loaded)
        while predict is not None:
            queries, choices = connection.recv()
            connection.send_bytes(predict_reply(predict, queries, choices))
    except (EOFError, OSError):  # the parent ended
        return


def _load_model(config, space, pool, models_folder: Path, name: str) -> Callable:
    """In the child: torch, the trained model, and its predict function."""
    import torch

    from ..learning.model import pool_tensors
    from ..learning.training_stage import load_trained

    torch.set_num_threads(1)  # one participant's model: one core, the other serves the page
    tensors = pool_tensors(pool.trajectories, config.training.with_state)
    model = load_trained(config, space, tensors, models_folder, name)

    def predict(queries: np.ndarray, choices: np.ndarray):
        with torch.no_grad():
            logits = model(tensors, torch.as_tensor(queries), torch.as_tensor(choices))
        marginals = [torch.softmax(z[0], dim=0).numpy() for z in logits]
        return name, marginals, int(space.index_of(np.array([[m.argmax() for m in marginals]]))[0])

    return predict


def model_predictor(config, space, pool, models_folder: Path, name: str):
    """A trained model's marginals and MAP for :class:`QuerySession`: on the page server's
    shared model process when there is one (:mod:`prefstudy.session.model_server`), else loaded
    in this kernel's own child process (:class:`ModelProcess`); None when ``name`` was not trained. Any number of queries
    works for ``set`` and ``compositional`` models."""
    from .model_server import shared_model

    if not (Path(models_folder) / name / "best_model.pt").is_file():
        return None
    shared = shared_model(_load_model, config, space, pool, Path(models_folder), name)
    return shared if shared is not None else ModelProcess(_load_model, config, space, pool, Path(models_folder), name)
