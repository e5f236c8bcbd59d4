"""The experimenter's learned model beside the page: its MAP after every answer, recorded in the
session file, and its marginals on the experimenter's panel. It runs outside the page's kernel,
which never imports torch: in the page server's one model process
(:mod:`prefstudy.session.model_server`), or, for a kernel started without one, in a child of
its own (:class:`ModelProcess`).
"""

from __future__ import annotations

import os
import pickle
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.errors import ArtifactError


class ModelProcess:
    """A predictor that lives in a child process: the page's kernel never imports torch, so
    the model loads on the other core while the page shows its first screen (a thread would
    hold the kernel's GIL for the 2-3 s of torch's import). A call waits for the load if it is
    not done, and re-raises the load's or the prediction's error. The child is a plain
    ``python -c`` (no re-import of the kernel's main module, as multiprocessing's spawn does),
    and it exits when this process closes the pipe or dies.

    Args:
        load: ``load(*args) -> predict``, a module-level function (the child imports it).
        args: its arguments, pickled to the child.
    """

    def __init__(self, load: Callable[..., Callable], *args) -> None:
        import subprocess
        import sys

        package_parent = str(Path(__file__).resolve().parents[2])  # the child imports this very package
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([package_parent, os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
        self._process = subprocess.Popen(
            [sys.executable, "-c", f"from {__name__} import _serve_predictions; _serve_predictions({os.getpid()})"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
        # The pool is about 1 MB pickled: writing it blocks until the child (still starting) reads it.
        self._handover = threading.Thread(target=self._send, args=((load, args),), daemon=True, name="model-handover")
        self._handover.start()

    def _send(self, message) -> None:
        try:
            pickle.dump(message, self._process.stdin)
            self._process.stdin.flush()
        except (BrokenPipeError, ValueError):  # the child is gone (or closed): __call__ says so
            pass

    def __call__(self, queries: np.ndarray, choices: np.ndarray):
        self._handover.join()
        self._send((queries, choices))
        try:
            ok, reply = pickle.load(self._process.stdout)
        except EOFError:
            raise ArtifactError(f"the experimenter's model process ended (exit code {self._process.wait()})") from None
        if not ok:
            raise reply
        return reply

    def close(self) -> None:
        """Stop the child: it exits when its input closes."""
        self._handover.join()
        self._process.stdin.close()
        self._process.wait(timeout=10)


def _serve_predictions(parent: int) -> None:
    """The child's loop: read ``(load, args)``, load, then answer each ``(queries, choices)``
    with ``(ok, result or error)`` until the parent closes the pipe or dies."""
    import sys

    from ..core.lifetime import die_with_parent

    die_with_parent(parent)
    source, sink = sys.stdin.buffer, sys.stdout.buffer
    sys.stdout = sys.stderr  # whatever the model prints must not corrupt the replies
    try:
        load, args = pickle.load(source)
    except EOFError:  # the parent ended before it sent the model's load
        return
    try:
        predict, error = load(*args), None
    except Exception as failure:  # noqa: BLE001 - sent to the parent, which raises it
        predict, error = None, failure
    while True:
        try:
            queries, choices = pickle.load(source)
        except EOFError:
            return
        try:
            reply = (False, error) if predict is None else (True, predict(queries, choices))
        except Exception as failure:  # noqa: BLE001 - sent to the parent, which raises it
            reply = (False, failure)
        pickle.dump(reply, sink)
        sink.flush()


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
