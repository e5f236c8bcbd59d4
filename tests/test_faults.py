"""Fault injection: every damaged, edited or concurrent case ends in a clear one-line error or
a rebuild, never in a wrong artifact counted fresh (issue 16).

Each case copies the session's smoke chain, breaks one thing, and asserts three things: the
exit code, the one-line message, and that no wrong artifact is left fresh.
"""

import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import psutil
import pytest

from prefstudy.chain.pending import executed_ok
from prefstudy.chain.runner import RUNS_ROOT, RunLock
from prefstudy.chain.stages import is_fresh
from prefstudy.core.artifacts import read_manifest
from prefstudy.core.config import load_config
from prefstudy.planning.planner import SymKPlanner, _payload_hash, cache_path, solve_all
from tests.conftest import ROOT, chain_command, run_chain
from tests.optimizer_steps import first_steps_env, first_steps_in

SMOKE = ROOT / "configs/smoke.yaml"


def one_line(result) -> str:
    lines = [line for line in result.stderr.splitlines() if line.startswith("error:") or line.startswith("interrupted:")]
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr[-2000:]
    return lines[0]


def stage(tmp, name):
    return tmp / "data/smoke" / name


def test_edited_baselines_are_refused_then_rebuilt(chain):
    table = (chain / "figures/smoke/table1.md").read_text()
    baselines = stage(chain, "04_targets_and_baselines/baselines.csv")
    original = baselines.read_bytes()
    lines = baselines.read_text().splitlines(keepends=True)
    row = next(i for i, line in enumerate(lines) if line.startswith("PR,none,TPR,"))
    lines[row] = "PR,none,TPR,0.5" + lines[row][len("PR,none,TPR,") + len(lines[row].split(",")[3]):]
    baselines.write_text("".join(lines))  # one number edited
    assert baselines.read_bytes() != original
    forced = run_chain(chain, "--from", "06", "--force")
    assert forced.returncode == 2 and "baselines.csv: changed since its stage wrote it" in one_line(forced)
    assert "--from 04" in one_line(forced)
    assert (chain / "figures/smoke/table1.md").read_text() == table  # nothing was built on the edit
    plain = run_chain(chain)
    assert plain.returncode == 0, plain.stderr[-2000:]
    assert "[04] targets_and_baselines: done" in plain.stdout
    assert baselines.read_bytes() == original and (chain / "figures/smoke/table1.md").read_text() == table
    assert is_fresh(load_config(SMOKE), "06_results_table")


def test_rewritten_costs_make_the_chain_rebuild_them(chain):
    costs = stage(chain, "03_simulated_users/costs.npz")
    original = costs.read_bytes()
    arrays = dict(np.load(costs))
    arrays["costs"] = arrays["costs"] + 1.0
    np.savez(costs, **arrays)  # a valid archive with wrong numbers
    config = load_config(SMOKE)
    assert not is_fresh(config, "03_simulated_users") and not is_fresh(config, "04_targets_and_baselines")
    plain = run_chain(chain)
    assert plain.returncode == 0 and "[03] simulated_users: done" in plain.stdout, plain.stderr[-2000:]
    assert costs.read_bytes() == original and is_fresh(config, "06_results_table")


def test_notebook_parameters_are_part_of_the_stage(chain):
    env_run = dict(cwd=ROOT, capture_output=True, text=True, timeout=600,
                   env={**__import__("os").environ, "MPLBACKEND": "agg"})
    notebook = str(ROOT / "notebooks/04_targets_and_baselines.ipynb")
    few = subprocess.run([sys.executable, "-m", "papermill", notebook, str(chain / "out.ipynb"), "-p", "config", str(SMOKE),
                          "-p", "bootstrap_draws", "5"], **env_run)
    assert few.returncode == 0, few.stderr[-2000:]
    manifest = read_manifest("smoke", "04_targets_and_baselines")
    assert manifest["inputs"]["parameters"]["bootstrap_draws"] == 5
    assert not is_fresh(load_config(SMOKE), "04_targets_and_baselines")  # the runner will redo it with the defaults
    misspelt = subprocess.run([sys.executable, "-m", "papermill", notebook, str(chain / "bad.ipynb"), "-p", "conifg", str(SMOKE)],
                              **env_run)
    assert misspelt.returncode != 0 and "notebook parameter 'conifg' is unknown" in misspelt.stderr
    assert not (chain / "data/default").exists()  # the default config was not run in its place


def test_a_second_run_of_the_same_config_is_refused(chain):
    with RunLock("smoke", SMOKE):
        fresh = run_chain(chain)  # every stage fresh: nothing to write, no lock needed
        second = run_chain(chain, "--from", "06", "--force")
    assert fresh.returncode == 0, fresh.stderr[-2000:]
    line = one_line(second)
    assert second.returncode == 2 and f"another run ({SMOKE}, PID {__import__('os').getpid()})" in line  # the holder's config
    assert ".run.lock" in line


def test_a_failed_execution_is_never_counted_done_nor_published(chain):
    executed = chain / "runs/smoke/06_results_table.ipynb"
    assert executed_ok(executed)
    notebook = json.loads(executed.read_text())
    notebook["metadata"]["papermill"]["exception"] = True
    executed.write_text(json.dumps(notebook))
    assert not executed_ok(executed)
    again = run_chain(chain, "--from", "06")
    assert again.returncode == 0 and "[06] results_table: running" in again.stdout
    assert executed_ok(executed)
    assert RUNS_ROOT == ROOT / "runs"  # executed notebooks are anchored at the project root, like data/


def test_scheduling_keys_do_not_retrain(chain, tmp_path):
    text = SMOKE.read_text().replace("  max_epochs: 2\n", "  max_epochs: 2\n  parallel: 1\n")
    text = text.replace(", set_distribution_none]", "]")
    (tmp_path / "cfg").mkdir()
    config = tmp_path / "cfg/smoke.yaml"
    config.write_text(text)
    result = run_chain(chain, "--to", "05", config=config)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "running 05" not in result.stdout and result.stdout.count("05] train_model") == 12


@pytest.mark.parametrize("text, message", [
    ("training:\n  models: []\n", "key 'training.models': give at least one model"),
    ("training:\n  models: [single_10, single_10]\n", "key 'training.models[1]': 'single_10' repeats"),
    ("users:\n  betas: [10, 10.0]\n", "key 'users.betas[1]': 10.0 repeats"),
    ("users:\n  betas: [10, 0.5, 0.5000001]\n", "key 'users.betas[2]': 0.5000001 has the same name '0.5'"),
    ("preferences: {}\n", "key 'preferences': give at least one sub-preference"),
    ("training:\n  max_epochs: .nan\n", "key 'training.max_epochs': nan is not a finite number"),
    ("training:\n  max_epochs: .inf\n", "key 'training.max_epochs': inf is not a finite number"),
    ("# only a comment\n", "the file is empty"),
    ("seed: 1\nseed: 2\n", "not valid YAML at line 2, column 1: key 'seed' given twice"),
    ("seed: [1\n", "not valid YAML at line 2, column 1"),
])
def test_bad_configs_are_refused_before_any_stage(tmp_path, text, message):
    config = tmp_path / "bad.yaml"
    config.write_text(text)
    result = run_chain(tmp_path, config=config)
    assert result.returncode == 2 and message in one_line(result) and str(config) in one_line(result)
    assert not (tmp_path / "data").exists() or not any((tmp_path / "data").rglob("manifest.json"))


def test_a_too_small_dataset_is_refused_up_front(tmp_path):
    """dataset.examples: 10 would give each split one sequence in silence (27 examples, 5 in
    test): refused before any stage, naming the key and the smallest size that gives every
    preference of every split an example; under plain papermill, notebook 03 refuses it too."""
    import dataclasses

    from prefstudy.core.errors import ConfigError
    from prefstudy.data.dataset import build_dataset, dataset_size_problem, sequences_per_split, smallest_examples
    from prefstudy.data.users import ChoiceModel
    from prefstudy.planning.preferences import preference_space

    (tmp_path / "cfg").mkdir()
    config = tmp_path / "cfg/smoke.yaml"
    config.write_text(SMOKE.read_text().replace("  examples: 6000\n", "  examples: 10\n"))
    result = run_chain(tmp_path, config=config)
    line = one_line(result)
    assert result.returncode == 2 and line == (
        f"error: {config}: key 'dataset.examples': 10 is too small: split train would get no query sequence, so its "
        "preferences would have no example; give at least 16 (with 27 preferences and dataset.replicates 1)"), line
    assert not (tmp_path / "data").exists() or not any((tmp_path / "data").rglob("manifest.json"))
    small = load_config(config)
    space = preference_space(small)
    assert smallest_examples(space, small) == 16  # 0.2 x 16 / 6 val preferences rounds to 1; 15 gives val none
    at = {n: dataclasses.replace(small, dataset=dataclasses.replace(small.dataset, examples=n)) for n in (15, 16)}
    assert dataset_size_problem(space, at[15]) is not None and dataset_size_problem(space, at[16]) is None
    assert sequences_per_split(space, at[16]) == {"train": 1, "val": 1, "test": 1}  # each preference one example
    with pytest.raises(ConfigError, match=r"key 'dataset.examples': 10 is too small.*give at least 16"):
        build_dataset(tmp_path, np.zeros(4, np.int64), np.zeros((4, space.size)), space, small, ChoiceModel(0.1))


def test_an_edited_source_file_reference_csv_or_notebook_cell_changes_every_stage(tmp_path, isolated):
    """A stage's identity holds the package's code and reference data (``*.py``, ``*.csv``) and
    its notebook's cell sources, not their outputs: an edit of any of the three makes it stale."""
    import shutil

    from prefstudy.chain import stages

    package = tmp_path / "prefstudy"
    shutil.copytree(ROOT / "prefstudy", package, ignore=shutil.ignore_patterns("__pycache__"))
    assert stages.source_hash(package) == stages.code_hash()
    for edited in ("learning/train.py", "data/reference/paper_pr_column.csv"):
        original = (package / edited).read_bytes()
        (package / edited).write_bytes(original + b"\n")
        assert stages.source_hash(package) != stages.code_hash(), edited
        (package / edited).write_bytes(original)
    (package / "notes.md").write_text("not code")
    assert stages.source_hash(package) == stages.code_hash()

    spec = stages.STAGE_BY_ID["04_targets_and_baselines"]
    notebooks = tmp_path / "notebooks"
    shutil.copytree(ROOT / "notebooks", notebooks)
    notebook = json.loads((notebooks / spec.notebook).read_text())
    assert stages.notebook_hash(spec, notebooks) == stages.notebook_hash(spec)
    code = next(c for c in notebook["cells"] if c["cell_type"] == "code" and c.get("outputs"))
    code["outputs"] = []  # what publishing rewrites: not part of the stage
    (notebooks / spec.notebook).write_text(json.dumps(notebook))
    assert stages.notebook_hash(spec, notebooks) == stages.notebook_hash(spec)
    code["source"] = [*code["source"], "\n# an edit"]
    (notebooks / spec.notebook).write_text(json.dumps(notebook))
    assert stages.notebook_hash(spec, notebooks) != stages.notebook_hash(spec)
    inputs = stages.stage_inputs(load_config(SMOKE), spec)  # what its manifest must match to be fresh
    assert inputs["code"] == stages.code_hash() and inputs["notebook"] == stages.notebook_hash(spec)


def test_near_ties_choose_the_same_query_on_every_cpu():
    """first_best: scores within 1e-9 of the best (a floating-point sum's last bits, which differ
    between CPU types) choose the first such index, where argmax would follow the noise."""
    from prefstudy.evaluation.active import first_best

    score = np.array([[0.5, 0.5 + 1e-12, 0.2], [0.1, 0.3, 0.3 - 5e-10], [-np.inf, 0.2, 0.1], [0.1, 0.2, 0.3]])
    assert first_best(score).tolist() == [0, 1, 1, 2] and np.argmax(score, axis=-1).tolist() == [1, 1, 1, 2]
    noise = np.random.default_rng(0).uniform(-1e-11, 1e-11, size=(50, *score.shape))
    assert all(first_best(score + n).tolist() == [0, 1, 1, 2] for n in noise)  # the same choice under any last-bits noise


def test_missing_figures_are_redrawn(chain):
    storyboard = chain / "figures/smoke/storyboard.png"
    heatmap = chain / "figures/smoke/table1_heatmap.png"
    storyboard.unlink()
    heatmap.unlink()
    config = load_config(SMOKE)
    assert not is_fresh(config, "02_trajectory_pool") and not is_fresh(config, "06_results_table")
    result = run_chain(chain)
    assert result.returncode == 0, result.stderr[-2000:]
    assert storyboard.is_file() and heatmap.is_file() and is_fresh(config, "06_results_table")


def test_damaged_artifacts_give_one_line_naming_the_file(chain):
    from prefstudy.core.artifacts import load_npz
    from prefstudy.core.errors import ArtifactError

    train = stage(chain, "03_simulated_users/train.npz")
    data = train.read_bytes()
    train.write_bytes(data[: len(data) // 2])
    with pytest.raises(ArtifactError, match=r"train\.npz: not a valid \.npz archive"):
        load_npz(train)
    manifest = stage(chain, "05_train_model/single_10/manifest.json")
    manifest.write_text(manifest.read_text()[:40])
    forced = run_chain(chain, "--from", "06", "--force")  # the earliest damage is named, with the --from that mends it
    assert forced.returncode == 2 and "train.npz: changed since its stage wrote it" in one_line(forced)
    assert "--from 03" in one_line(forced)
    train.write_bytes(data)
    forced = run_chain(chain, "--from", "06", "--force")
    assert forced.returncode == 2 and "single_10/manifest.json: damaged" in one_line(forced)
    stage(chain, "04_targets_and_baselines/manifest.json").write_text("[]")
    assert not is_fresh(load_config(SMOKE), "04_targets_and_baselines")


class CountingSymK(SymKPlanner):
    """SymK, counting the problems it is asked to plan (a cache hit asks nothing)."""

    def __init__(self, version: str | None = None) -> None:
        self.solved: list[str] = []
        self._version = version

    @property
    def version(self) -> str:
        return self._version or super().version

    def solve(self, task, k, timeout_s):
        self.solved.append(task.label)
        return super().solve(task, k, timeout_s)


def _tiny_tasks(config):
    from prefstudy.planning.compile import planning_task, study_episodes
    from prefstudy.planning.preferences import preference_space

    space = preference_space(config)
    return [planning_task(e, space, p, config.planner) for e in study_episodes(config) for p in range(-1, space.size)]


def _resign(path, data) -> None:
    """Write an edited entry with its own hash recomputed by the planner module (self-consistent)."""
    data["sha256"] = _payload_hash(data)
    path.write_text(json.dumps(data))


def test_an_edited_planner_cache_entry_is_not_trusted(tiny_config, tmp_path):
    """Entries edited and re-signed (the issue's plans[1] := plans[0]), copied from another
    problem's file, or made by another planner version are planned again and rewritten."""
    tasks = _tiny_tasks(tiny_config)
    k, timeout = tiny_config.planner.top_k, tiny_config.planner.timeout_s
    cache = tmp_path / "cache"
    first = CountingSymK()
    want = solve_all(tasks, first, k, timeout, 2, cache)
    assert len(first.solved) == len(tasks) and all(len(r.plans) == k for r in want)
    paths = [cache_path(cache, t, k, first) for t in tasks]
    entries = [p.read_bytes() for p in paths]
    again = CountingSymK()
    assert solve_all(tasks, again, k, timeout, 2, cache) == want and again.solved == []  # trusted as written

    data = json.loads(entries[1])
    data["plans"][1], data["costs"][1] = data["plans"][0], data["costs"][0]
    _resign(paths[1], data)
    paths[2].write_bytes(entries[0])  # another problem's entry, self-consistent
    replanned = CountingSymK()
    assert solve_all(tasks, replanned, k, timeout, 2, cache) == want
    assert sorted(replanned.solved) == sorted([tasks[1].label, tasks[2].label])
    assert [p.read_bytes() for p in paths] == entries  # rewritten as the planner gives them

    newer = CountingSymK(version="symk, a later adapter")
    assert solve_all(tasks, newer, k, timeout, 2, cache) == want and len(newer.solved) == len(tasks)


def test_a_cache_entry_that_fails_the_plan_check_is_discarded_and_planned_again(tiny_config, tmp_path, monkeypatch):
    from prefstudy.planning import planner as planner_module
    from prefstudy.planning.pool import plan_pool, save_pool

    tasks = _tiny_tasks(tiny_config)
    cache = tmp_path / "cache"
    save_pool(tmp_path / "want.json", plan_pool(tasks, tiny_config, cache_dir=cache, show_progress=False))
    path = cache_path(cache, tasks[1], tiny_config.planner.top_k, SymKPlanner())
    entry = path.read_bytes()
    data = json.loads(entry)
    pick = next(i for i, (name, _) in enumerate(data["plans"][0]) if name == "pick")
    data["plans"][0] = data["plans"][0][: pick - 2] + data["plans"][0][pick:]  # walks to nothing, picks from afar
    _resign(path, data)
    counting = CountingSymK()
    monkeypatch.setitem(planner_module.PLANNERS, "symk", lambda: counting)
    said: list[str] = []
    for _ in range(2):  # the second run finds the entry planned again, and says nothing
        save_pool(tmp_path / "got.json", plan_pool(tasks, tiny_config, cache_dir=cache, show_progress=False, say=said.append))
    assert (tmp_path / "got.json").read_bytes() == (tmp_path / "want.json").read_bytes()
    assert counting.solved == [tasks[1].label] and path.read_bytes() == entry
    assert len(said) == 1 and said[0].startswith(f"{path}: its cached plans fail the plan check (")
    assert "discarded, planning it again" in said[0]


def test_a_cache_entry_cut_to_its_first_plan_and_re_signed_is_planned_again(tiny_config, tmp_path, monkeypatch):
    """An entry cut to its first plan and re-signed passes every check an entry can carry (a top-k
    planner may find fewer plans), so an entry of fewer than k plans is planned again: the pool
    keeps every plan (committed code: trusted, and 02's pool lost the plan, even under --force)."""
    tasks = _tiny_tasks(tiny_config)
    k, timeout = tiny_config.planner.top_k, tiny_config.planner.timeout_s
    cache = tmp_path / "cache"
    want = solve_all(tasks, CountingSymK(), k, timeout, 2, cache)
    path = cache_path(cache, tasks[0], k, SymKPlanner())
    entry = path.read_bytes()
    data = json.loads(entry)
    assert k >= 2 and len(data["plans"]) == k
    data["plans"], data["costs"] = data["plans"][:1], data["costs"][:1]
    _resign(path, data)
    again = CountingSymK()
    assert solve_all(tasks, again, k, timeout, 2, cache) == want and again.solved == [tasks[0].label]
    assert path.read_bytes() == entry  # rewritten whole


def test_a_forced_stage_02_reads_no_planner_cache_entry(tiny_config, tmp_path, monkeypatch):
    """In a notebook of ``run --force`` (the runner sets PREFSTUDY_FORCE=1 for its children),
    plan_pool plans every problem and checks every plan again, and rewrites the cache: a forced
    stage recomputes (committed code: --force read the whole cache)."""
    from prefstudy.planning import planner as planner_module
    from prefstudy.planning.pool import plan_pool, save_pool

    tasks = _tiny_tasks(tiny_config)
    cache = tmp_path / "cache"
    save_pool(tmp_path / "want.json", plan_pool(tasks, tiny_config, cache_dir=cache, show_progress=False))
    counting = CountingSymK()
    monkeypatch.setitem(planner_module.PLANNERS, "symk", lambda: counting)
    plan_pool(tasks, tiny_config, cache_dir=cache, show_progress=False)
    assert counting.solved == []  # not forced: read from the cache
    monkeypatch.setenv("PREFSTUDY_FORCE", "1")  # prefstudy.core.artifacts.FORCE_ENV, as the runner's Child sets it
    save_pool(tmp_path / "got.json", plan_pool(tasks, tiny_config, cache_dir=cache, show_progress=False))
    assert sorted(counting.solved) == sorted(t.label for t in tasks)
    assert (tmp_path / "got.json").read_bytes() == (tmp_path / "want.json").read_bytes()


def test_a_cache_entry_whose_costs_are_out_of_order_is_planned_again(tiny_config, tmp_path):
    """Plans and their costs swapped together and re-signed: whole, unrepeated, and of k plans, but
    not in the order a top-k planner gives them; planned again, and the result in cost order
    (fails when the "costs out of order" check is removed: the swapped entry is then trusted)."""
    tasks = _tiny_tasks(tiny_config)
    k, timeout = tiny_config.planner.top_k, tiny_config.planner.timeout_s
    cache = tmp_path / "cache"
    want = solve_all(tasks, CountingSymK(), k, timeout, 2, cache)
    index = next(i for i, r in enumerate(want) if len(r.costs) >= 2 and r.costs[0] < r.costs[1])
    path = cache_path(cache, tasks[index], k, SymKPlanner())
    entry = path.read_bytes()
    data = json.loads(entry)
    data["plans"][:2], data["costs"][:2] = data["plans"][1::-1], data["costs"][1::-1]
    _resign(path, data)
    again = CountingSymK()
    assert solve_all(tasks, again, k, timeout, 2, cache) == want and again.solved == [tasks[index].label]
    assert path.read_bytes() == entry


def test_the_runner_repeats_a_discarded_cache_entrys_line(chain):
    """A smoke cache entry that fails the plan check, read when stage 02 reruns: the runner's own
    output carries the notebook's line naming the entry (committed code: only the executed
    notebook had it)."""
    config = load_config(SMOKE)
    tasks = _tiny_tasks(config)
    cache = chain / "data/planner_cache"
    for task in tasks:  # the first entry with a pick that a cut walk makes impossible
        path = cache_path(cache, task, config.planner.top_k, SymKPlanner())
        data = json.loads(path.read_text())
        pick = next((i for i, (name, _) in enumerate(data["plans"][0]) if name == "pick" and i >= 2), None)
        if pick is not None:
            break
    data["plans"][0] = data["plans"][0][: pick - 2] + data["plans"][0][pick:]
    _resign(path, data)
    pool_file = stage(chain, "02_trajectory_pool/trajectory_pool.json")
    want = pool_file.read_bytes()
    pool_file.unlink()
    result = run_chain(chain, "--to", "02")
    assert result.returncode == 0, result.stderr[-2000:]
    assert re.search(rf"^\[02\] trajectory_pool: {re.escape(str(path))}: its cached plans fail the plan check \(.*discarded, "
                     "planning it again", result.stdout, re.MULTILINE), result.stdout
    assert pool_file.read_bytes() == want  # the entry planned again, as the planner gives it


def test_the_runner_says_a_checkpoint_of_other_code_is_retrained(tmp_path, capsys):
    """train_one's own line for a checkpoint of another run (other code, data or settings), in a
    notebook's outputs, gives the runner's "checkpoint from other code: retraining" (committed
    code: the checkpoint was dropped without a line on the runner's output)."""
    import nbformat
    import torch

    from prefstudy.chain.children import resumed_note
    from prefstudy.learning.train import _resume

    checkpoint = tmp_path / "checkpoint_0.pt"
    torch.save({"key": "another run's"}, checkpoint)
    _resume(None, checkpoint, "this run's")  # returns before it touches the run
    printed = capsys.readouterr().out
    cell = nbformat.v4.new_code_cell("train()", outputs=[nbformat.v4.new_output("stream", name="stdout", text=printed)])
    executed = tmp_path / "05.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=[cell]), executed)
    assert resumed_note(executed) == " (checkpoint from other code: retraining)"


def test_planner_temp_folders_of_dead_processes_are_removed_on_the_next_run(tiny_config, tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    leftover = tmp_path / f"prefstudy-symk-{dead.pid}-x1y2"  # as a planner killed mid-run leaves it
    (leftover / "output.sas").parent.mkdir()
    (leftover / "output.sas").write_text("begin_version")
    running = tmp_path / f"prefstudy-symk-{__import__('os').getpid()}-a3b4"  # a live process's: left alone
    running.mkdir()
    counting = CountingSymK()
    tasks = _tiny_tasks(tiny_config)[:1]
    assert not solve_all(tasks, counting, tiny_config.planner.top_k, tiny_config.planner.timeout_s, 1)[0].error
    assert not leftover.exists() and running.is_dir()
    assert [p.name for p in tmp_path.glob("prefstudy-symk-*")] == [running.name]  # the run's own folders are gone too


def interruptible() -> None:
    """A child that Ctrl-C reaches even when pytest itself was started in the background of a
    non-interactive shell (whose children inherit SIGINT ignored, and Python then installs no
    KeyboardInterrupt handler)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_stops_the_run_and_a_rerun_resumes_to_the_same_bytes(chain):
    """Ctrl-C once a model has a checkpoint: exit 130, one line, nothing left running; the rerun
    resumes from the checkpoint's step (it says so, and its first optimiser step is that step + 1:
    a "lying" resume that prints the line and restores nothing fails here) to the bytes of an
    uninterrupted run."""
    import os
    import shutil

    model = chain / "data/smoke/05_train_model/distribution_none"
    want = (model / "evaluation.csv").read_bytes()
    shutil.rmtree(model)  # only this model must train: the others are fresh
    env = {**os.environ, "PREFSTUDY_DATA": str(chain / "data"), "PREFSTUDY_FIGURES": str(chain / "figures"), "MPLBACKEND": "agg"}
    run = subprocess.Popen([sys.executable, "-m", "prefstudy", "run", "--config", str(SMOKE), "--runs-dir", str(chain / "runs"),
                            "--from", "05"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           preexec_fn=interruptible)
    deadline = time.time() + 300
    while time.time() < deadline and not list(model.glob("checkpoint_*.pt")):  # until it has a checkpoint
        time.sleep(0.1)
    family = psutil.Process(run.pid).children(recursive=True)
    assert any("ipykernel" in " ".join(p.cmdline()) for p in family if p.is_running()), "no kernel was training"
    run.send_signal(signal.SIGINT)
    _, stderr = run.communicate(timeout=60)  # a liveness bound, not a timing (kernels get 4 s, then are killed)
    assert run.returncode == 130
    lines = [line for line in stderr.splitlines() if line.startswith("interrupted:")]
    assert len(lines) == 1 and "resume with: python -m prefstudy run --config" in lines[0] and "Traceback" not in stderr
    assert list(model.glob("checkpoint_*.pt")) and not (model / "manifest.json").exists(), "not interrupted mid-training"
    time.sleep(0.5)
    assert not [p for p in family if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    args, env = chain_command(chain, "--from", "05")
    resumed = subprocess.run(args, cwd=ROOT, env=first_steps_env(env, chain / "first-steps"), capture_output=True, text=True,
                             timeout=1500)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    said = re.search(r"\] train_model distribution_none: done in [\d.]+ s \(resumed from step ([1-9]\d*)\)", resumed.stdout)
    assert said, resumed.stdout
    # from the checkpoint, not from scratch (which gives the same bytes: training is deterministic, so
    # a resume that only says so would pass on the bytes): the one process that trained took its first
    # optimiser step at the checkpoint's step + 1, its optimiser's state restored
    assert first_steps_in(chain / "first-steps") == [int(said.group(1)) + 1]
    assert (model / "evaluation.csv").read_bytes() == want


def stage_like_notebook(path, *cells: str):
    """A notebook at ``path`` with a stage's ``config`` parameters cell, then ``cells``."""
    import nbformat

    notebook = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("config = ''", metadata={"tags": ["parameters"]}),
                                               *(nbformat.v4.new_code_cell(source) for source in cells)])
    notebook.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(notebook, path)
    return path


def test_a_kernel_death_is_named_as_such(tmp_path):
    """A kernel killed mid-run (as the OOM killer does) is "the kernel died", not "did not start"."""
    from prefstudy.chain.runner import execute_stage
    from prefstudy.core.errors import PrefstudyError

    path = stage_like_notebook(tmp_path / "dies.ipynb", "print('started')", "import os, signal\nos.kill(os.getpid(), signal.SIGKILL)")
    with pytest.raises(PrefstudyError) as raised:
        execute_stage(path, tmp_path / "out.ipynb", SMOKE, 120)
    assert str(raised.value).startswith("dies.ipynb: the kernel died while the notebook ran (killed by a signal")
    assert "did not start" not in str(raised.value) and str(tmp_path / "out.ipynb") in str(raised.value)


def test_a_cell_past_the_cell_timeout_is_named_with_the_fix(tmp_path):
    """A cell that outruns ``--cell-timeout`` is one line naming the timeout and the option that
    lifts it, not nbclient's traceback (whose last line is a row of dashes)."""
    from prefstudy.chain.runner import execute_stage
    from prefstudy.core.errors import PrefstudyError

    path = stage_like_notebook(tmp_path / "slow.ipynb", "import time\ntime.sleep(60)")
    with pytest.raises(PrefstudyError) as raised:
        execute_stage(path, tmp_path / "out.ipynb", SMOKE, 3)
    message = str(raised.value)
    assert message.startswith("slow.ipynb: a cell ran longer than the cell timeout (3 s: ") and "\n" not in message
    assert "rerun with a larger --cell-timeout" in message and str(tmp_path / "out.ipynb") in message


def test_only_the_training_notebooks_cells_run_without_a_time_limit_by_default(chain):
    """A Table I model trains for hours in one cell: stage 05's cells have no limit unless
    ``--cell-timeout`` gives one; every other stage's have 1800 s."""
    from prefstudy.chain.pending import stale_variants
    from prefstudy.chain.stages import STAGE_BY_ID

    config = load_config(SMOKE)

    def timeouts(stage_id, given):
        return {args[3] for _, _, args in stale_variants(config, STAGE_BY_ID[stage_id], SMOKE, chain / "runs/smoke", True, given)}

    assert timeouts("05_train_model", None) == {"none"} and timeouts("02_trajectory_pool", None) == {"1800"}
    assert timeouts("05_train_model", 60) == {"60"} == timeouts("06_results_table", 60)
    assert run_chain(chain, "--to", "01", "--force", "--cell-timeout", "600").returncode == 0  # the option still reaches the child


def test_the_runner_says_from_which_step_a_training_resumed(tmp_path):
    """train_one prints "resumed at step N"; the runner's progress line says "resumed from step N"
    (read from the executed notebook's outputs or the child's log; the chain's own case is
    test_ctrl_c_stops_the_run_and_a_rerun_resumes_to_the_same_bytes)."""
    import tempfile

    import nbformat

    from prefstudy.chain.children import resumed_note

    cell = nbformat.v4.new_code_cell("train()", outputs=[nbformat.v4.new_output("stream", name="stdout",
                                                                                 text="grid point 1 of 1\nresumed at step 120\n")])
    executed = tmp_path / "05.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=[cell]), executed)
    assert resumed_note(executed) == " (resumed from step 120)"
    nbformat.write(nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("train()")]), executed)
    assert resumed_note(executed) == ""  # started afresh: nothing said
    with tempfile.TemporaryFile(mode="w+") as log:
        log.write("resumed at step 7\n")
        assert resumed_note(tmp_path / "missing.ipynb", log) == " (resumed from step 7)"


def test_smaller_cases(chain, tmp_path):
    import os
    import stat

    from prefstudy.core.artifacts import atomic_write_text

    empty = run_chain(chain, "--from", "05", "--to", "03")
    assert empty.returncode == 2 and "--from 05 --to 03: the range is empty" in one_line(empty)
    atomic_write_text(tmp_path / "a.txt", "x")
    assert stat.S_IMODE(os.stat(tmp_path / "a.txt").st_mode) == 0o666 & ~_umask()
    again = run_chain(chain, "--to", "02")
    assert again.returncode == 0 and "without encryption" not in again.stdout + again.stderr
    assert f"artifacts in {chain / 'data/smoke'}/" in again.stdout  # the data root it really used


def _umask():
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_a_bad_notebook_parameter_value_names_the_parameter():
    from prefstudy.core.config import StudyConfig
    from prefstudy.core.errors import ConfigError
    from prefstudy.planning.domain_files import soft_goal_table
    from prefstudy.planning.kitchen import Episode

    with pytest.raises(ConfigError, match=r"notebook parameter 'example_preference': 99 is not a preference id; give 0 to 26"):
        soft_goal_table(StudyConfig(name="x"), Episode("e", ()), 99)


# Round 2 (issue 24): no stale stage reported fresh, read-only results, no orphan writers,
# publishing as a set, one-line errors for the smaller cases.

def test_a_session_saved_after_06_makes_it_stale(chain):
    config = load_config(SMOKE)
    assert is_fresh(config, "06_results_table")
    sessions = chain / "data/smoke/sessions"
    sessions.mkdir(parents=True, exist_ok=True)
    (sessions / "someone.json").write_text("{}")
    assert not is_fresh(config, "06_results_table")  # the sessions it scores are part of what it read
    again = run_chain(chain, "--from", "06", "--to", "06")
    assert again.returncode == 0 and "[06] results_table: running" in again.stdout, again.stderr[-2000:]
    executed = (chain / "runs/smoke/06_results_table.ipynb").read_text()
    assert "refused: " in executed and "someone.json: key 'format'" in executed  # skipped and listed, not fatal


def test_a_companion_study_run_after_06_makes_it_stale(chain):
    """Notebook 06 shows the other readings of the split and the robustness study: their
    stages 04 and 05 are part of what it read."""
    import shutil

    config = load_config(SMOKE)
    assert is_fresh(config, "06_results_table")
    companion = chain / "data/split_examples/04_targets_and_baselines"
    shutil.copytree(chain / "data/smoke/04_targets_and_baselines", companion)  # as if the leaky reading had run
    assert not is_fresh(config, "06_results_table")
    shutil.rmtree(companion)
    assert is_fresh(config, "06_results_table")


def test_an_edited_config_refuses_a_later_from(chain, tmp_path):
    (tmp_path / "cfg").mkdir()
    edited = tmp_path / "cfg/smoke.yaml"
    edited.write_text(SMOKE.read_text() + "users:\n  tau: 0.2\n")
    table = (chain / "figures/smoke/table1.md").read_bytes()
    for extra in ((), ("--force",)):
        result = run_chain(chain, "--from", "06", *extra, config=edited)
        line = one_line(result)
        assert result.returncode == 2 and "03_simulated_users" in line and "--from 03" in line, line
    assert (chain / "figures/smoke/table1.md").read_bytes() == table  # nothing was rebuilt from the old tau's data


def test_is_fresh_agrees_with_the_runner_on_an_edited_config(chain, tmp_path):
    """users.tau edited: 03 and everything after it is stale for is_fresh, as for the runner's
    --from check, although 06's own inputs (its seed section, 04's and 05's content) did not change."""
    from prefstudy.chain.stages import STAGES, stale_problem

    (tmp_path / "cfg").mkdir()
    edited = tmp_path / "cfg/smoke.yaml"
    edited.write_text(SMOKE.read_text() + "users:\n  tau: 0.2\n")
    config = load_config(edited)
    fresh = {spec.id: is_fresh(config, spec.id, next(iter(config.training.models)) if spec.variants else None) for spec in STAGES}
    assert fresh == {"01_pddl_domain": True, "02_trajectory_pool": True, **{spec.id: False for spec in STAGES[2:]}}
    for i, spec in enumerate(STAGES):  # what the runner's --from check of the stages up to this one says
        assert (stale_problem(config, STAGES[: i + 1], str(edited)) is None) == fresh[spec.id], spec.id
    assert all(is_fresh(load_config(SMOKE), spec.id) for spec in STAGES if not spec.variants)  # the original still is


def read_only(folder, *command):
    """``command`` in a mount namespace where ``folder`` is a read-only bind mount (as a
    read-only share would be; root ignores permission bits, a read-only mount it cannot)."""
    import shlex

    script = f"mount --bind -o ro {shlex.quote(str(folder))} {shlex.quote(str(folder))} && exec {shlex.join(command)}"
    return ["unshare", "-rm", "sh", "-c", script]


def test_a_read_only_data_folder(chain):
    import shutil

    if shutil.which("unshare") is None or subprocess.run(read_only(chain / "data", "true")).returncode != 0:
        pytest.skip("this machine cannot make a read-only bind mount in a user namespace (unshare -rm)")
    from tests.conftest import chain_command

    args, env = chain_command(chain)
    before = {p: p.stat().st_mtime_ns for p in (chain / "data").rglob("*")}
    fresh = subprocess.run(read_only(chain / "data", *args), cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert fresh.returncode == 0, fresh.stderr[-2000:]
    assert "up to date, skipped" in fresh.stdout and {p: p.stat().st_mtime_ns for p in (chain / "data").rglob("*")} == before
    args, env = chain_command(chain, "--from", "06", "--force")
    must_write = subprocess.run(read_only(chain / "data", *args), cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    line = one_line(must_write)
    assert must_write.returncode == 2 and "cannot write here (Read-only file system)" in line and "PREFSTUDY_DATA" in line


def test_roots_that_are_files_give_one_line(chain, tmp_path):
    import os

    from tests.conftest import chain_command

    (tmp_path / "a_file").write_text("x")
    for variable in ("PREFSTUDY_DATA", "PREFSTUDY_FIGURES"):
        args, env = chain_command(chain)
        result = subprocess.run(args, cwd=ROOT, env={**env, variable: str(tmp_path / "a_file")}, capture_output=True, text=True,
                                timeout=300)
        assert result.returncode == 2 and f"{variable}={tmp_path / 'a_file'}: not a folder" in one_line(result)
    assert os.path.isfile(tmp_path / "a_file")


def test_no_writer_outlives_a_killed_runner(chain):
    from tests.conftest import chain_command

    args, env = chain_command(chain, "--from", "05", "--force")
    run = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    family = []
    while time.time() < deadline:  # until a kernel is training
        family = [p for p in psutil.Process(run.pid).children(recursive=True) if p.is_running()]
        if any("ipykernel" in " ".join(p.cmdline()) for p in family):
            break
        time.sleep(0.2)
    time.sleep(2)
    family = psutil.Process(run.pid).children(recursive=True)
    assert any("ipykernel" in " ".join(p.cmdline()) for p in family), "no kernel was training"
    run.kill()  # SIGKILL: the runner can clean nothing up
    run.wait()
    _, alive = psutil.wait_procs(family, timeout=10)
    assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE], [" ".join(p.cmdline())[:120] for p in alive]
    second = run_chain(chain, "--from", "05")  # admitted: the lock died with the runner
    assert second.returncode == 0, second.stderr[-2000:]
    assert is_fresh(load_config(SMOKE), "05_train_model", "distribution_none")


def test_publishing_is_all_or_nothing(chain, tmp_path, monkeypatch, capsys):
    import os
    import shutil

    from prefstudy.chain import pending
    from prefstudy.chain import publish as runner
    from prefstudy.chain.stages import STAGES

    notebooks = tmp_path / "notebooks"
    shutil.copytree(ROOT / "notebooks", notebooks)
    monkeypatch.setattr(pending, "NOTEBOOKS", notebooks)
    before = {p.name: p.read_bytes() for p in notebooks.iterdir()}
    calls = []
    real = runner.publishable

    def interrupted_at_the_third(notebook):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(notebook)

    monkeypatch.setattr(runner, "publishable", interrupted_at_the_third)
    with pytest.raises(KeyboardInterrupt):
        runner.publish(chain / "runs/smoke", list(STAGES))
    assert {p.name: p.read_bytes() for p in notebooks.iterdir()} == before  # all old, no leftovers
    assert "notebooks/ is unchanged" in capsys.readouterr().err
    monkeypatch.setattr(runner, "publishable", real)
    renames = []
    real_replace = os.replace

    def ctrl_c_during_the_renames(source, target):
        renames.append(target)
        if len(renames) == 2:
            os.kill(os.getpid(), signal.SIGINT)  # held back until every notebook is renamed
        real_replace(source, target)

    monkeypatch.setattr(runner.os, "replace", ctrl_c_during_the_renames)
    with pytest.raises(KeyboardInterrupt):
        runner.publish(chain / "runs/smoke", list(STAGES))
    assert len(renames) == len(STAGES) and "every notebook in notebooks/ is new" in capsys.readouterr().err
    assert all(not p.name.endswith(".publishing") for p in notebooks.iterdir())
    from prefstudy.chain import runner as chain_runner

    renames.clear()
    monkeypatch.setattr(runner.os, "replace", lambda source, target: (renames.append(target), os.kill(os.getpid(), signal.SIGTERM)
                                                                      if len(renames) == 2 else None, real_replace(source, target)))
    previous = signal.signal(signal.SIGTERM, chain_runner.terminate_as_interrupt)  # as the command line installs it
    monkeypatch.setattr(chain_runner, "_TERMINATED", False)
    try:
        with pytest.raises(KeyboardInterrupt):
            runner.publish(chain / "runs/smoke", list(STAGES))
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert len(renames) == len(STAGES) and chain_runner._interrupted_status() == 143  # SIGTERM held back, then 143


def test_publishing_on_a_full_disk_gives_one_line_and_leaves_no_temp_file(chain, tmp_path, monkeypatch, capsys):
    import errno
    import os
    import pathlib
    import shutil

    from prefstudy.chain import cli, pending

    notebooks = tmp_path / "notebooks"
    shutil.copytree(ROOT / "notebooks", notebooks)
    monkeypatch.setattr(pending, "NOTEBOOKS", notebooks)
    before = {p.name: p.read_bytes() for p in notebooks.iterdir()}
    real = pathlib.Path.write_text
    staged = []

    def disk_full_at_the_third(self, text, *args, **kwargs):
        if not self.name.endswith(".publishing"):
            return real(self, text, *args, **kwargs)
        staged.append(self)
        if len(staged) == 3:
            real(self, text[: len(text) // 2])  # what a full disk leaves: a part written
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, text, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", disk_full_at_the_third)
    previous = signal.getsignal(signal.SIGTERM)
    try:
        status = cli.main(["run", "--config", str(SMOKE), "--runs-dir", str(chain / "runs"), "--publish"])
    finally:
        signal.signal(signal.SIGTERM, previous)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert status == 2 and len(staged) == 3 and "Traceback" not in err, err[-2000:]
    assert lines == [f"error: {staged[2]}: cannot write it (No space left on device); notebooks/ is unchanged: "
                     "free some space (or fix the folder) and publish again"], lines
    assert {p.name: p.read_bytes() for p in notebooks.iterdir()} == before  # no temp file, nothing replaced


def test_a_model_folder_copied_over_another_is_refused(chain):
    import shutil

    models = chain / "data/smoke/05_train_model"
    shutil.rmtree(models / "single_10")
    shutil.copytree(models / "single_none", models / "single_10")
    result = run_chain(chain, "--from", "06")
    line = one_line(result)
    assert result.returncode == 2 and "'05_train_model/single_none' lies in the folder of '05_train_model/single_10'" in line


def test_a_writer_whose_run_owner_died_writes_nothing(tmp_path):
    """A process that carries a run owner's identity (a sweep task's notebook) and outlives it:
    its next artifact write exits the process before the rename, and nothing lands; while the
    owner lives, the same write lands."""
    from prefstudy.core.lifetime import OWNER_DIED_STATUS, OWNER_ENV

    owner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    identity = f"{__import__('socket').gethostname()} {owner.pid} {psutil.Process(owner.pid).create_time():.3f}"
    write = [sys.executable, "-c", "import sys; from pathlib import Path; from prefstudy.core.artifacts import atomic_write_bytes; "
             "atomic_write_bytes(Path(sys.argv[1]), b'x')"]
    env = {**__import__("os").environ, OWNER_ENV: identity}
    alive = subprocess.run([*write, str(tmp_path / "while_alive.bin")], env=env, cwd=ROOT)
    owner.kill()
    owner.wait()
    dead = subprocess.run([*write, str(tmp_path / "after_death.bin")], env=env, cwd=ROOT)
    assert alive.returncode == 0 and (tmp_path / "while_alive.bin").read_bytes() == b"x"
    assert dead.returncode == OWNER_DIED_STATUS
    assert sorted(p.name for p in tmp_path.iterdir()) == ["while_alive.bin"]  # no file, no temporary file


def test_sweep_notebooks_die_with_the_driver(chain, tmp_path):
    """kill -9 of the sweep's driver (its run lock dies with it): its tasks' notebooks are
    killed by the tasks' watch of the driver, not seconds later with Ray's workers, so no
    checkpoint is written after the driver's death (the watch polls every 0.1 s; a write
    within 0.5 s of the death is allowed for the watch's poll and the kill)."""
    from tests.conftest import chain_command
    from tests.test_sweep import long_training_config

    config = long_training_config(chain, tmp_path, ("distribution_none", "compositional_single_1"), epochs=100)  # killed, never run out
    folders = [chain / "data/smoke_long/05_train_model" / m for m in ("distribution_none", "compositional_single_1")]
    args, env = chain_command(chain, "--to", "05", config=config, command="sweep")
    sweep = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and not all(list(f.glob("checkpoint_*.pt")) for f in folders):
        time.sleep(0.1)
    notebooks = [p for p in psutil.process_iter(["cmdline"])
                 if str(config) in " ".join(p.info["cmdline"] or []) and "execute" in (p.info["cmdline"] or [])]
    notebooks += [c for p in notebooks for c in p.children(recursive=True)]
    assert len(notebooks) >= 4, "two tasks were not training"  # two execute children and their kernels
    sweep.kill()
    died = time.time()
    sweep.wait()
    gone, alive = psutil.wait_procs(notebooks, timeout=10)
    assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE], [" ".join(p.cmdline())[:100] for p in alive]
    time.sleep(3)  # what a notebook left running would write in this time
    written = {f.name: max(c.stat().st_mtime for c in f.glob("checkpoint_*.pt")) - died for f in folders}
    assert all(after < 0.5 for after in written.values()), written
