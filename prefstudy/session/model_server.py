"""One process that serves the experimenter's model to every kernel of a page server.

Without it each of Voilà's kernels starts its own :class:`~prefstudy.session.model_process.ModelProcess`:
torch's import and the model's load, about 3 s of CPU and 300 MB per participant, which is
what twenty participants arriving within a minute cannot afford on two cores. ``sessions
serve`` starts :func:`serve_models` beside Voilà and hands its kernels the address and key
(:data:`ADDRESS_ENV`, :data:`KEY_ENV`); :func:`~prefstudy.session.model_process.model_predictor` then
gives a kernel a :class:`SharedModel`, and a kernel without them (a notebook run, a plain Voilà)
its own process, as before.

The server loads each model once: a kernel names what it wants by the pickled ``(load, args)``
call it would make in its own process, and kernels that send the same call share the result.
Predictions are made one at a time per model (a forward pass on one participant's answers
takes a few milliseconds).
"""

from __future__ import annotations

import hashlib
import os
import pickle
import secrets
import threading
from collections.abc import Callable
from multiprocessing.connection import AuthenticationError, Client, Listener

import numpy as np

from ..core.errors import ArtifactError

ADDRESS_ENV = "PREFSTUDY_MODEL_SERVER"  # the server's Unix socket
KEY_ENV = "PREFSTUDY_MODEL_SERVER_KEY"  # its authentication key, hex: only the page server's kernels may connect


def new_key() -> str:
    """A fresh authentication key (hex) for :func:`serve_models`."""
    return secrets.token_hex(16)


def serve_models(address: str, key: str, parent: int | None = None) -> None:
    """Serve predictions on the Unix socket ``address`` until killed (or, with ``parent``, until
    that process dies): one thread per kernel connected, one load per distinct model."""
    from ..core.lifetime import die_with_parent

    if parent is not None:
        die_with_parent(parent)
    listener = Listener(address, family="AF_UNIX", authkey=bytes.fromhex(key))
    models = _Models()
    while True:
        try:
            connection = listener.accept()
        except (AuthenticationError, EOFError, OSError):  # a stranger, or a kernel gone while connecting
            continue
        threading.Thread(target=_serve_kernel, args=(connection, models), daemon=True, name="model-client").start()


class _Model:
    """One model of the server: loaded by the first kernel that asks, then shared."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._loaded = False
        self._predict: Callable | None = None
        self._error: Exception | None = None

    def load(self, call: bytes) -> None:
        with self._lock:
            if self._loaded:
                return
            try:
                load, args = pickle.loads(call)  # a kernel's module the server cannot import fails here
                self._predict = load(*args)
            except Exception as failure:  # noqa: BLE001 - sent to every kernel that asks, which raises it
                self._error = failure
            self._loaded = True

    def reply(self, queries: np.ndarray, choices: np.ndarray) -> tuple[bool, object]:
        if self._predict is None:
            return False, self._error
        with self._lock:
            try:
                return True, self._predict(queries, choices)
            except Exception as failure:  # noqa: BLE001 - sent to the kernel, which raises it
                return False, failure


class _Models:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._models: dict[str, _Model] = {}

    def get(self, call: bytes) -> _Model:
        with self._lock:
            model = self._models.setdefault(hashlib.sha256(call).hexdigest(), _Model())
        model.load(call)  # outside the server's lock: a load does not hold up another model's kernels
        return model


def _serve_kernel(connection, models: _Models) -> None:
    with connection:
        try:
            model = models.get(connection.recv_bytes())
            while True:
                queries, choices = connection.recv()
                connection.send(model.reply(queries, choices))
        except (EOFError, OSError):  # the kernel closed its end, or died
            return


class SharedModel:
    """A kernel's end of :func:`serve_models`, called as a :class:`~prefstudy.session.model_process.ModelProcess` is:
    ``predict(queries, choices)``. It connects and names its model on a thread (the first call
    waits for that), and raises :class:`ArtifactError` when the server cannot be reached.

    Args:
        address: the server's socket. key: its key (hex).
        load: ``load(*args) -> predict``, a module-level function. args: its arguments.
    """

    def __init__(self, address: str, key: str, load: Callable[..., Callable], *args) -> None:
        self._address = address
        self._connection = None
        self._failure: str | None = None
        self._handover = threading.Thread(target=self._connect, args=(key, pickle.dumps((load, args))), daemon=True,
                                          name="model-handover")
        self._handover.start()

    def _connect(self, key: str, call: bytes) -> None:
        try:
            self._connection = Client(self._address, family="AF_UNIX", authkey=bytes.fromhex(key))
            self._connection.send_bytes(call)
        except (AuthenticationError, EOFError, OSError, ValueError) as failure:
            self._failure = f"{failure.__class__.__name__}: {failure}"

    def __call__(self, queries: np.ndarray, choices: np.ndarray):
        self._handover.join()
        if self._connection is None:
            raise ArtifactError(f"the experimenter's model server at {self._address} cannot be reached ({self._failure}); "
                                "restart the page server (make session)")
        try:
            self._connection.send((queries, choices))
            ok, reply = self._connection.recv()
        except (EOFError, OSError):
            raise ArtifactError(f"the experimenter's model server at {self._address} has ended; restart the page server "
                                "(make session)") from None
        if not ok:
            raise reply
        return reply

    def close(self) -> None:
        """Close this kernel's connection (the server goes on for the others)."""
        self._handover.join()
        if self._connection is not None:
            self._connection.close()


def shared_model(load: Callable[..., Callable], *args) -> SharedModel | None:
    """A :class:`SharedModel` on the page server's model server, when this process was started
    under one (:data:`ADDRESS_ENV` and :data:`KEY_ENV` set); else None."""
    address, key = os.environ.get(ADDRESS_ENV), os.environ.get(KEY_ENV)
    return SharedModel(address, key, load, *args) if address and key else None
