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

The accept loop only accepts: each connection proves it has the key on a thread of its own,
within :data:`HANDSHAKE_S`, so a local process that connects and says nothing holds up no
kernel. The protocol is :mod:`prefstudy.session.model_process`'s, and so are the kernel's
deadlines (:class:`~prefstudy.session.model_process.ModelLink`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import socket
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Client, Connection, Listener, answer_challenge, deliver_challenge

from .model_process import ModelLink, load_reply, predict_reply

ADDRESS_ENV = "PREFSTUDY_MODEL_SERVER"  # the server's Unix socket
KEY_ENV = "PREFSTUDY_MODEL_SERVER_KEY"  # its authentication key, hex: only the page server's kernels may connect
HANDSHAKE_S = 10.0  # a kernel proves it has the key in milliseconds; a peer silent this long is dropped
STARTING_S = 10.0  # a model server (re)starting on a busy machine listens within this (about 1 s when idle)
BACKLOG = 64  # connections waiting for the accept loop: a wave of kernels starting at once


def new_key() -> str:
    """A fresh authentication key (hex) for :func:`serve_models`."""
    return secrets.token_hex(16)


def serve_models(address: str, key: str, parent: int | None = None) -> None:
    """Serve predictions on the Unix socket ``address`` until killed (or, with ``parent``, until
    that process dies): one thread per kernel connected, one load per distinct model. A socket
    file left at ``address`` (a server killed before) is replaced."""
    from ..core.lifetime import die_with_parent

    if parent is not None:
        die_with_parent(parent)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(address)
    listener = Listener(address, family="AF_UNIX", backlog=BACKLOG)  # no authkey: accept() must not wait on a peer
    models, authkey = _Models(), bytes.fromhex(key)
    while True:
        try:
            connection = listener.accept()
        except OSError:  # a peer gone while connecting, or no file descriptor left for a moment
            time.sleep(0.05)
            continue
        threading.Thread(target=_serve_kernel, args=(connection, authkey, models), daemon=True, name="model-client").start()


def _shut(connection: Connection) -> None:
    """Shut ``connection``'s socket down: a read blocked on it (in another thread) returns."""
    with contextlib.suppress(OSError):
        with socket.fromfd(connection.fileno(), socket.AF_UNIX, socket.SOCK_STREAM) as duplicate:
            duplicate.shutdown(socket.SHUT_RDWR)


def _handshake(connection: Connection, authkey: bytes, timeout_s: float, server: bool) -> None:
    """multiprocessing's challenge, both ways, in the order of an authenticated Listener
    (``server``) or Client; a peer silent for ``timeout_s`` has its socket shut down, and the
    handshake fails (AuthenticationError, EOFError or OSError)."""
    watchdog = threading.Timer(timeout_s, _shut, args=(connection,))
    watchdog.daemon = True
    watchdog.start()
    try:
        if server:
            deliver_challenge(connection, authkey)
            answer_challenge(connection, authkey)
        else:
            answer_challenge(connection, authkey)
            deliver_challenge(connection, authkey)
    finally:
        watchdog.cancel()


def authenticated(connection: Connection, authkey: bytes, timeout_s: float = HANDSHAKE_S) -> bool:
    """Whether the peer of ``connection`` proves within ``timeout_s`` that it has ``authkey``."""
    try:
        _handshake(connection, authkey, timeout_s, server=True)
        return True
    except Exception:  # noqa: BLE001 - a stranger, a wrong key, a silent peer (shut down) or one gone
        return False


def connect(address: str, authkey: bytes, timeout_s: float = HANDSHAKE_S) -> Connection:
    """A connection to the model server at ``address``, authenticated within ``timeout_s``: a
    stopped server (whose socket still queues connections) does not hold the caller."""
    connection = Client(address, family="AF_UNIX")
    started = time.monotonic()
    try:
        _handshake(connection, authkey, timeout_s, server=False)
    except (EOFError, OSError):
        connection.close()
        if time.monotonic() - started < timeout_s:  # not the watchdog: the server went away
            raise
        raise ConnectionError(f"no handshake within {timeout_s:g} s (the server is stopped or stuck)") from None
    except BaseException:
        connection.close()
        raise
    return connection


class _Model:
    """One model of the server: loaded by the first kernel that asks, then shared."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._loaded = False
        self._predict: Callable | None = None
        self._reply: tuple[bool, str | None] = (False, "the model has not loaded")

    def load(self, call: bytes) -> tuple[bool, str | None]:
        """Load (once); the reply that says whether the model is there."""
        with self._lock:
            if not self._loaded:
                self._predict, self._reply = load_reply(call)
                self._loaded = True
            return self._reply

    def reply(self, queries, choices) -> bytes:
        with self._lock:
            return predict_reply(self._predict, queries, choices)


class _Models:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._models: dict[str, _Model] = {}

    def get(self, call: bytes) -> _Model:
        with self._lock:
            return self._models.setdefault(hashlib.sha256(call).hexdigest(), _Model())


def _serve_kernel(connection: Connection, authkey: bytes, models: _Models) -> None:
    with connection:
        if not authenticated(connection, authkey):
            return
        try:
            call = connection.recv_bytes()
            model = models.get(call)
            loaded = model.load(call)  # outside the server's lock: a load does not hold up another model's kernels
            connection.send(loaded)
            while loaded[0]:
                queries, choices = connection.recv()
                connection.send_bytes(model.reply(queries, choices))
        except (EOFError, OSError):  # the kernel closed its end, or died
            return


class SharedModel(ModelLink):
    """A kernel's end of :func:`serve_models`, called as a :class:`~prefstudy.session.model_process.ModelProcess` is:
    ``predict(queries, choices)``. It connects and names its model on a thread (the first call
    waits for that), raises :class:`~prefstudy.session.model_process.ModelUnavailable` when the
    server cannot be reached, fails or is late, and connects again after losing the server (the
    page server restarts it).

    Args:
        address: the server's socket. key: its key (hex).
        load: ``load(*args) -> predict``, a module-level function. args: its arguments.
    """

    reconnects = True

    def __init__(self, address: str, key: str, load: Callable[..., Callable], *args) -> None:
        import pickle

        self._address, self._key = address, bytes.fromhex(key)
        super().__init__(f"the experimenter's model server at {address}", pickle.dumps((load, args)))

    def _connect(self) -> Connection:
        # The server may still be starting (its socket not there yet), or starting again after
        # the page server restarted it: a kernel tries for a while before it goes without.
        deadline = time.monotonic() + STARTING_S
        while True:
            try:
                return connect(self._address, self._key)
            except (FileNotFoundError, ConnectionRefusedError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def _ended(self) -> str:
        return f"{self.where} has ended; the page server restarts it, or restart the page server (make session)"


def shared_model(load: Callable[..., Callable], *args) -> SharedModel | None:
    """A :class:`SharedModel` on the page server's model server, when this process was started
    under one (:data:`ADDRESS_ENV` and :data:`KEY_ENV` set); else None."""
    address, key = os.environ.get(ADDRESS_ENV), os.environ.get(KEY_ENV)
    return SharedModel(address, key, load, *args) if address and key else None
