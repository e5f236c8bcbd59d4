"""No writer outlives its run: each process of a run dies with its parent.

The runner starts one ``execute`` child per notebook (its own session, so that Ctrl-C reaches
the runner alone), and each child starts a kernel. A runner killed with SIGKILL, or by the
OOM killer, cannot stop them, so each asks Linux to send it SIGKILL when its parent dies
(``PR_SET_PDEATHSIG``): the child when the runner dies, the kernel when its child dies.

A sweep's notebooks run in Ray's workers, not under the process that holds the run's lock (the
sweep's driver), so their parent outlives it. They carry the driver's identity in
:data:`OWNER_ENV` instead: a task watches it and kills its notebook when it dies, and every
artifact write checks it just before its rename (:func:`exit_if_owner_died`), so that nothing
lands after the owner's death even on a machine too busy to run the watch in time.
"""

from __future__ import annotations

import os
import signal
import sys

PARENT_ENV = "PREFSTUDY_EXECUTE_PID"  # set by an ``execute`` child for the kernel it starts
OWNER_ENV = "PREFSTUDY_RUN_OWNER"  # "host pid start-time" of the process holding the run's lock (a sweep's driver)
OWNER_DIED_STATUS = 137  # what a writer exits with when the run's owner has died (as if killed)
_PR_SET_PDEATHSIG = 1


def owner_identity() -> str:
    """This process as :data:`OWNER_ENV` names it: host, PID and start time (a reused PID is not it)."""
    import socket

    import psutil

    return f"{socket.gethostname()} {os.getpid()} {psutil.Process().create_time():.3f}"


def owner_alive(identity: str | None = None) -> bool:
    """Whether the process named by :func:`owner_identity` (default: this process's
    :data:`OWNER_ENV`) still runs; True when none is named, or when it is on another node
    (this node cannot see it; Ray stops a dead driver's tasks there)."""
    import socket

    import psutil

    identity = os.environ.get(OWNER_ENV, "") if identity is None else identity
    host, _, rest = identity.partition(" ")
    pid, _, created = rest.partition(" ")
    if host != socket.gethostname() or not pid.isdigit():
        return True
    try:
        process = psutil.Process(int(pid))
        return process.status() != psutil.STATUS_ZOMBIE and f"{process.create_time():.3f}" == created
    except psutil.NoSuchProcess:
        return False


def exit_if_owner_died(*leftovers: str | os.PathLike) -> None:
    """In a process that writes for a run: when the run's owner (:data:`OWNER_ENV`) has died,
    remove ``leftovers`` (a write's temporary file) and exit at once, as if killed: its lock is
    gone, so another run may own the data now."""
    if os.environ.get(OWNER_ENV) and not owner_alive():
        for path in leftovers:
            try:
                os.unlink(path)
            except FileNotFoundError:
                pass
        os._exit(OWNER_DIED_STATUS)


def die_with_parent(parent: int | None = None) -> bool:
    """Have this process killed when its parent dies (Linux; elsewhere nothing happens).

    Args:
        parent: the PID the parent is expected to have; when it is no longer this process's
            parent (it died before the request was made), the process exits at once.

    Returns:
        Whether the request was made.
    """
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        return False
    if parent is not None and os.getppid() != parent:
        os._exit(1)
    return True


def kernel_dies_with_its_child() -> None:
    """In a kernel started by an ``execute`` child: die with that child."""
    parent = os.environ.get(PARENT_ENV)
    if parent and parent.isdigit() and os.getppid() == int(parent):
        die_with_parent(int(parent))
