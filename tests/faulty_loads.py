"""Models that fail, for the page's model tests, in a module the model's process imports by its
name (pytest imports test modules under other names)."""

import os
import signal

ERRORS = {"RuntimeError": RuntimeError, "ValueError": ValueError, "EOFError": EOFError}
TORN = "PytorchStreamReader failed reading zip archive: failed finding central directory\n  (a second line the page must not show)"


def raising_load(error: str):
    """A load that raises ``error`` (a name of :data:`ERRORS`), as ``torch.load`` does on a torn file."""
    raise ERRORS[error](TORN)


def failing_then_working(errors: tuple[str, ...]):
    """A predictor for a page's session: its first calls raise ``errors`` (names of
    :data:`ERRORS`; "" is a call that works), the later ones answer ("faulty", None, 0)."""
    calls = iter(errors)

    def predict(queries, choices):
        error = next(calls, "")
        if error:
            raise ERRORS[error]("x" * 5000 + "\nsecond line")  # long and multi-line: the panel shows one bounded line
        return "faulty", None, 0

    return predict


def working(pid_file: str):
    """A predictor that answers ("faulty", None, 0), and writes the PID of the process it runs
    in to ``pid_file`` (so that a test can stop that process)."""
    with open(pid_file, "w") as out:
        out.write(str(os.getpid()))
    return lambda queries, choices: ("faulty", None, 0)


def stop_myself():
    """A load that stops its own process (SIGSTOP): a model stuck before it answers."""
    os.kill(os.getpid(), signal.SIGSTOP)
