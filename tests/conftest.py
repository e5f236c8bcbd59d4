import fcntl
import json
import os
import shutil
import subprocess
import sys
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
# (make nbval seeds runs/nbval-data/planner_cache with it too). tests/test_chain.py fails when the smoke chain
# plans anything the fixture lacks; refresh with
#   cp <a run's data>/planner_cache/* tests/fixtures/planner_cache/
PLANNER_CACHE = ROOT / "tests/fixtures/planner_cache"


@pytest.fixture(scope="session")
def smoke_chain(tmp_path_factory):
    """The whole smoke chain, run once per test session (treat it as read-only), on the committed
    planner cache of its problems (:data:`PLANNER_CACHE`): (its folder, the run's completed process).

    Under pytest-xdist the workers share one run: the first to need it runs it under a lock in the
    session's common temporary folder, the others wait for it and read its recorded output.
    """
    if "PYTEST_XDIST_WORKER" not in os.environ:  # one process
        tmp = tmp_path_factory.mktemp("chain")
        return tmp, _run_smoke_chain(tmp)
    shared = tmp_path_factory.getbasetemp().parent  # common to the workers of this session
    tmp, record = shared / "chain", shared / "chain.json"
    with open(shared / "chain.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not record.exists():
            shutil.rmtree(tmp, ignore_errors=True)  # a worker whose run failed left it: run it again
            tmp.mkdir()
            first = _run_smoke_chain(tmp)
            record.write_text(json.dumps({"args": first.args, "returncode": first.returncode,
                                          "stdout": first.stdout, "stderr": first.stderr}))
    return tmp, subprocess.CompletedProcess(**json.loads(record.read_text()))


def _run_smoke_chain(tmp: Path) -> subprocess.CompletedProcess:
    shutil.copytree(PLANNER_CACHE, tmp / "data/planner_cache")
    first = run_chain(tmp)
    assert first.returncode == 0, first.stderr[-3000:]
    return first


@pytest.fixture
def smoke_model(smoke_chain, monkeypatch):
    """(config, preference space, pool, models folder) of the smoke chain, whose models folder has
    the compositional model at β = 1; ``PREFSTUDY_DATA`` points at its data."""
    from prefstudy.core.artifacts import stage_dir
    from prefstudy.planning.pool import load_pool
    from prefstudy.planning.preferences import preference_space

    monkeypatch.setenv("PREFSTUDY_DATA", str(smoke_chain[0] / "data"))
    config = load_config(ROOT / "configs/smoke.yaml")
    pool = load_pool(stage_dir(config.name, "02_trajectory_pool") / "trajectory_pool.json")
    return config, preference_space(config), pool, stage_dir(config.name, "05_train_model")


@pytest.fixture
def chain(smoke_chain, tmp_path, monkeypatch):
    """A private copy of the smoke chain's data, figures and executed notebooks."""
    source, _ = smoke_chain
    for part in ("data", "figures", "runs"):
        shutil.copytree(source / part, tmp_path / part, symlinks=True)
    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("PREFSTUDY_FIGURES", str(tmp_path / "figures"))
    return tmp_path
