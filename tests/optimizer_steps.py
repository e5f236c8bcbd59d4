"""What a resumed training run really restored: the optimiser's step count at the first
optimiser step it takes. A resume that prints "resumed at step N" and restores nothing starts at
step 1, and its result is the same bytes (training is deterministic), so only this tells them apart."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from torch.optim.optimizer import register_optimizer_step_post_hook

HOOKS = Path(__file__).resolve().parent / "hooks"  # its sitecustomize.py hooks every process started with it
FOLDER_ENV = "PREFSTUDY_TEST_FIRST_STEPS"
STEP_SLEEP_ENV = "PREFSTUDY_TEST_STEP_SLEEP_S"
KERNEL_START_SLEEP_ENV = "PREFSTUDY_TEST_KERNEL_START_SLEEP_S"


@contextlib.contextmanager
def optimizer_steps() -> Iterator[list[int]]:
    """In this process: the optimiser's step count after each optimiser step taken in the block
    (the largest over its parameters), in order."""
    seen: list[int] = []

    def record(optimizer, args, kwargs) -> None:
        seen.append(max((int(s["step"]) for s in optimizer.state.values() if "step" in s), default=0))

    handle = register_optimizer_step_post_hook(record)
    try:
        yield seen
    finally:
        handle.remove()


def hooked_env(env: dict, **variables: str) -> dict:
    """``env`` with tests/hooks first on ``PYTHONPATH`` (its sitecustomize.py runs in every Python
    process started with it) and ``variables``, which tell the hooks what to do."""
    path = os.pathsep.join(p for p in (str(HOOKS), env.get("PYTHONPATH", "")) if p)
    return {**env, "PYTHONPATH": path, **variables}


def first_steps_env(env: dict, folder: Path) -> dict:
    """``env`` for a subprocess whose every Python process records its first optimiser step's
    count in ``folder`` (read with :func:`first_steps_in`)."""
    folder.mkdir(parents=True, exist_ok=True)
    return hooked_env(env, **{FOLDER_ENV: str(folder)})


def slowed_env(env: dict, seconds: float) -> dict:
    """``env`` for a subprocess whose every Python process sleeps ``seconds`` after each optimiser
    step (a kill meant to land mid-training then does, however idle the machine)."""
    return hooked_env(env, **{STEP_SLEEP_ENV: str(seconds)})


def slow_kernel_start_env(env: dict, seconds: float) -> dict:
    """``env`` for a server whose every IPython kernel sleeps ``seconds`` before it starts (one
    kernel among many started together on a busy core)."""
    return hooked_env(env, **{KERNEL_START_SLEEP_ENV: str(seconds)})


def first_steps_in(folder: Path) -> list[int]:
    """The first optimiser step's count of each process that trained (in pid order)."""
    return [int(p.read_text()) for p in sorted(folder.glob("*.txt"))]
