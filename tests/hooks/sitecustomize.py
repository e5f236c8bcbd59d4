"""Imported at the start of every Python process of a test that puts this folder first on
``PYTHONPATH`` and sets ``PREFSTUDY_TEST_FIRST_STEPS`` to a folder (:func:`tests.optimizer_steps.first_steps_in`):
when the process imports torch's optimisers, an optimiser-step hook writes the step count that
the process's first optimiser step reached to ``<folder>/<pid>.txt``. A run resumed from a
checkpoint at step N writes N + 1 (its optimiser's state came back); a run that only says it
resumed writes 1. The hook is installed only on that import: other processes never load torch.

``PREFSTUDY_TEST_KERNEL_START_SLEEP_S``: every IPython kernel started with it sleeps that long
before it starts (a kernel slow to start, as one of many started together on a busy core is)."""

import importlib.abc
import importlib.machinery
import os
import sys
import time

FOLDER = os.environ.get("PREFSTUDY_TEST_FIRST_STEPS")
# seconds slept after every optimiser step: a test that kills a run mid-training slows it, so that
# the kill lands before its end on an idle machine too (sleeping changes no number)
STEP_SLEEP_S = float(os.environ.get("PREFSTUDY_TEST_STEP_SLEEP_S", "0"))


def _first_step(optimizer, args, kwargs) -> None:
    if STEP_SLEEP_S:
        time.sleep(STEP_SLEEP_S)
    if not FOLDER or getattr(_first_step, "written", False):
        return
    _first_step.written = True
    steps = [int(state["step"]) for state in optimizer.state.values() if "step" in state]
    with open(os.path.join(FOLDER, f"{os.getpid()}.txt"), "w") as out:
        out.write(str(max(steps, default=0)))


class _HookOnImport(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name != "torch.optim.optimizer":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and spec.loader is not None:
            execute = spec.loader.exec_module

            def exec_module(module):
                execute(module)
                module.register_optimizer_step_post_hook(_first_step)

            spec.loader.exec_module = exec_module
        return spec


if FOLDER or STEP_SLEEP_S:
    sys.meta_path.insert(0, _HookOnImport())


def _is_kernel() -> bool:
    try:
        with open("/proc/self/cmdline", "rb") as cmdline:  # sys.argv is not set yet when site runs
            return b"ipykernel_launcher" in cmdline.read()
    except OSError:
        return False


KERNEL_START_SLEEP_S = float(os.environ.get("PREFSTUDY_TEST_KERNEL_START_SLEEP_S", "0"))
if KERNEL_START_SLEEP_S and _is_kernel():
    time.sleep(KERNEL_START_SLEEP_S)
