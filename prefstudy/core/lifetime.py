"""No writer outlives its run: each process of a run dies with its parent.

The runner starts one ``execute`` child per notebook (its own session, so that Ctrl-C reaches
the runner alone), and each child starts a kernel. A runner killed with SIGKILL, or by the
OOM killer, cannot stop them, so each asks Linux to send it SIGKILL when its parent dies
(``PR_SET_PDEATHSIG``): the child when the runner dies, the kernel when its child dies.
"""

from __future__ import annotations

import os
import signal
import sys

PARENT_ENV = "PREFSTUDY_EXECUTE_PID"  # set by an ``execute`` child for the kernel it starts
_PR_SET_PDEATHSIG = 1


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
