import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from prefstudy.core.config import load_config

ROOT = Path(__file__).resolve().parent.parent

TINY = """
seed: 0
episodes:
  count: 1
preferences:
  subtask_order:
    feature: fruit_before_bowl
    values: {bowl_first: 1.0, fruit_first: -1.0}
planner:
  top_k: 2
  workers: 2
"""


def pytest_collection_modifyitems(config, items):
    """``make unit`` runs the suite on two pytest-xdist workers (``--dist loadgroup``). The tests
    that read the smoke chain go last, so that the workers run the others while the chain is
    built (:func:`pytest_sessionstart`); test_browser's tests share one worker, as they share its
    JupyterLab server."""
    for item in items:
        if item.module.__name__.rpartition(".")[2] == "test_browser":
            item.add_marker(pytest.mark.xdist_group("jupyterlab"))
    items.sort(key=lambda item: "smoke_chain" in item.fixturenames)  # stable: each part keeps its order


@pytest.fixture
def isolated(tmp_path, monkeypatch):
    """Artifacts and figures go under tmp_path."""
    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("PREFSTUDY_FIGURES", str(tmp_path / "figures"))
    return tmp_path


@pytest.fixture
def write_config(tmp_path):
    def write(text: str, name: str = "cfg") -> Path:
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        return path

    return write


@pytest.fixture
def tiny_config(write_config):
    return load_config(write_config(TINY, "tiny"))


def chain_command(tmp, *extra, config="configs/smoke.yaml", command="run") -> tuple[list[str], dict]:
    """``python -m prefstudy run`` (or ``sweep``) with artifacts, figures and executed notebooks
    under tmp: the command line and its environment."""
    env = {**os.environ, "PREFSTUDY_DATA": str(tmp / "data"), "PREFSTUDY_FIGURES": str(tmp / "figures"), "MPLBACKEND": "agg"}
    return [sys.executable, "-m", "prefstudy", command, "--config", str(config), "--runs-dir", str(tmp / "runs"), *extra], env


def run_chain(tmp, *extra, config="configs/smoke.yaml", cwd=None, command="run", **popen):
    args, env = chain_command(tmp, *extra, config=config, command=command)
    return subprocess.run(
        args,
        cwd=cwd or ROOT, env=env, capture_output=True, text=True, timeout=1500, **popen,
    )


# SymK's results for the smoke and default runs' problems, as the planner cache holds them (each
# entry signed with its problem's and the planner's hash, verified when read; a miss is planned as
# usual): stage 02's cold planning is tested in tests/test_planning.py, not again in every chain run
# (make nbval seeds data/planner_cache with it too). tests/test_chain.py fails when the smoke chain
# plans anything the fixture lacks; refresh with
#   cp <a run's data>/planner_cache/* tests/fixtures/planner_cache/
PLANNER_CACHE = ROOT / "tests/fixtures/planner_cache"


SMOKE_CHAIN = "smoke_chain"  # the built chain's folder, under the test session's (shared) temporary folder
_SMOKE_BUILD: dict = {}  # the controller's build of the smoke chain (process, waiting thread)


def _build_smoke_chain(folder: Path) -> tuple[subprocess.Popen, threading.Thread]:
    """Start the smoke chain in ``folder``; a thread writes its exit status, stdout and stderr
    to ``folder/result.json`` (atomically) when it ends."""
    import json

    shutil.copytree(PLANNER_CACHE, folder / "data/planner_cache")
    args, env = chain_command(folder)
    process = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def wait() -> None:
        stdout, stderr = process.communicate()
        (folder / "result.json.tmp").write_text(json.dumps({"returncode": process.returncode, "stdout": stdout, "stderr": stderr}))
        (folder / "result.json.tmp").replace(folder / "result.json")

    thread = threading.Thread(target=wait, daemon=True)
    thread.start()
    return process, thread


def pytest_sessionstart(session):
    """Under pytest-xdist, the controller starts the smoke chain at once, in the session's
    temporary folder that every worker shares: the workers run the tests that do not need it
    meanwhile, and :func:`smoke_chain` waits for it."""
    if getattr(session.config.option, "numprocesses", None) and not os.environ.get("PYTEST_XDIST_WORKER"):
        folder = session.config._tmp_path_factory.getbasetemp() / SMOKE_CHAIN
        folder.mkdir()
        _SMOKE_BUILD["process"], _SMOKE_BUILD["thread"] = _build_smoke_chain(folder)


def pytest_sessionfinish(session):
    """The controller's build ends with the session (all of it was needed, or none was)."""
    process = _SMOKE_BUILD.get("process")
    if process is not None and process.poll() is None:
        process.kill()
        _SMOKE_BUILD["thread"].join(timeout=30)


@pytest.fixture(scope="session")
def smoke_chain(tmp_path_factory):
    """The whole smoke chain, run once per test session (treat it as read-only), on the committed
    planner cache of its problems (:data:`PLANNER_CACHE`): the xdist controller's build
    (:func:`pytest_sessionstart`), waited for, or built here when pytest runs alone."""
    import json

    if os.environ.get("PYTEST_XDIST_WORKER"):
        folder = tmp_path_factory.getbasetemp().parent / SMOKE_CHAIN
        deadline = time.monotonic() + 1800
        while not (folder / "result.json").exists() and time.monotonic() < deadline:
            time.sleep(1)
        assert (folder / "result.json").exists(), f"the smoke chain was not built in {folder} within 30 min"
    else:
        folder = tmp_path_factory.mktemp(SMOKE_CHAIN)
        _build_smoke_chain(folder)[1].join()
    first = subprocess.CompletedProcess(args=[], **json.loads((folder / "result.json").read_text()))
    assert first.returncode == 0, first.stderr[-3000:]
    return folder, first


@pytest.fixture
def chain(smoke_chain, tmp_path, monkeypatch):
    """A private copy of the smoke chain's data, figures and executed notebooks."""
    source, _ = smoke_chain
    for part in ("data", "figures", "runs"):
        shutil.copytree(source / part, tmp_path / part, symlinks=True)
    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("PREFSTUDY_FIGURES", str(tmp_path / "figures"))
    return tmp_path
