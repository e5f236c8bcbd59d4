"""``python -m prefstudy sweep``: the training runs as tasks of an embedded Ray (issue 11).

Each case copies the session's smoke chain, removes trained models, and trains them again
through Ray; the runner's bytes are the reference.
"""

import re
import shutil
import signal
import subprocess
import time

import psutil

from prefstudy.learning.train import load_checkpoint
from tests.conftest import ROOT, chain_command, run_chain
from tests.optimizer_steps import first_steps_env, first_steps_in, slowed_env
from tests.test_faults import interruptible

SMOKE = ROOT / "configs/smoke.yaml"
MODELS = "05_train_model"


def two_model_config(tmp_path, models=("distribution_none", "compositional_single_1")):
    """The smoke config with fewer models (a scheduling key: the same data folder and identities)."""
    folder = tmp_path / "two"
    folder.mkdir()
    text = SMOKE.read_text()
    start = text.index("  models:")
    path = folder / "smoke.yaml"
    path.write_text(text[:start] + f"  models: [{', '.join(models)}]\n")
    return path


def test_sweep_trains_on_ray_and_its_tables_equal_the_runners(chain, smoke_chain):
    source, _ = smoke_chain
    retrained = ("distribution_none", "compositional_single_1", "set_distribution_none")  # one per architecture
    for model in retrained:
        shutil.rmtree(chain / "data/smoke" / MODELS / model)
    shutil.rmtree(chain / "data/smoke/06_results_table")
    result = run_chain(chain, "--from", "05", "--to", "06", command="sweep")
    assert result.returncode == 0, result.stderr[-3000:]
    assert "3 training task(s) on embedded Ray, 2 CPUs; 10 of 13 up to date" in result.stdout
    assert "(13/13 tasks done)" in result.stdout
    for evaluation in sorted((source / "data/smoke" / MODELS).glob("*/evaluation.csv")):
        model = evaluation.parent.name
        assert (chain / "data/smoke" / MODELS / model / "evaluation.csv").read_bytes() == evaluation.read_bytes(), model
    for table in ("table1.csv", "table1_extension.csv"):
        assert (chain / "data/smoke/06_results_table" / table).read_bytes() == (source / "data/smoke/06_results_table" / table).read_bytes()
    again = run_chain(chain, "--from", "05", "--to", "06", command="sweep")
    assert again.returncode == 0 and "sweep:" not in again.stdout  # nothing stale: Ray is not even started


def long_training_config(chain, tmp_path, models=("distribution_none",), epochs: int = 12):
    """A longer-training copy of the smoke config, on the smoke chain's stages 01-04: 12 epochs
    (240 evaluations), long enough that a kill at the first checkpoint lands mid-training, short
    enough for the uninterrupted reference run (the resume test asserts the first); a test that never
    lets training finish takes more, so that no task ends before the others have started."""
    config = tmp_path / "smoke_long.yaml"
    config.write_text(SMOKE.read_text().replace("max_epochs: 2", f"max_epochs: {epochs}\n  patience: 100000").split("  models:")[0]
                      + f"  models: [{', '.join(models)}]\n")
    (chain / "runs/smoke_long").mkdir()
    for stage in sorted((chain / "data/smoke").glob("0[1-4]_*")):
        shutil.copytree(stage, chain / "data/smoke_long" / stage.name)
        shutil.copy(chain / "runs/smoke" / f"{stage.name}.ipynb", chain / "runs/smoke_long" / f"{stage.name}.ipynb")
    return config


def test_a_killed_sweep_resumes_to_the_same_numbers(chain, tmp_path):
    config = long_training_config(chain, tmp_path)
    reference = run_chain(chain, "--to", "05", config=config)
    assert reference.returncode == 0 and "[04] targets_and_baselines: up to date" in reference.stdout, reference.stderr[-2000:]
    folder = chain / "data/smoke_long" / MODELS / "distribution_none"
    want = (folder / "evaluation.csv").read_bytes()
    shutil.rmtree(folder)
    args, env = chain_command(chain, "--to", "05", config=config, command="sweep")
    # 180 steps at 0.05 s each: the kill lands mid-training even where the steps alone take a second
    sweep = subprocess.Popen(args, cwd=ROOT, env=slowed_env(env, 0.05), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=interruptible)
    deadline = time.time() + 180
    while time.time() < deadline and not list(folder.glob("checkpoint_*.pt")):
        time.sleep(0.1)
    family = psutil.Process(sweep.pid).children(recursive=True)
    sweep.send_signal(signal.SIGINT)  # Ctrl-C (SIGTERM takes the same path, with 143: tests/test_faults.py)
    _, stderr = sweep.communicate(timeout=120)  # a liveness bound, not a timing: it stops, and says so
    assert sweep.returncode == 130, stderr[-2000:]
    assert "resume with: python -m prefstudy sweep --config" in stderr and "Traceback" not in stderr
    assert list(folder.glob("checkpoint_*.pt")) and not (folder / "manifest.json").exists(), "not killed mid-training"
    time.sleep(1)
    executing = [p for p in psutil.process_iter(["cmdline"]) if str(config) in " ".join(p.info["cmdline"] or [])]
    assert not [p for p in family + executing if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    (checkpoint,) = folder.glob("checkpoint_*.pt")
    saved = load_checkpoint(checkpoint)["state"]
    assert not saved["done"], "the kill came after the end of training: nothing left to resume"
    saved = saved["step"]
    args, env = chain_command(chain, "--to", "05", config=config, command="sweep")
    resumed = subprocess.run(args, cwd=ROOT, env=first_steps_env(env, tmp_path / "first-steps"), capture_output=True, text=True, timeout=1500)
    assert resumed.returncode == 0 and "(1/1 tasks done)" in resumed.stdout, resumed.stderr[-2000:]
    assert re.search(rf"train_model distribution_none: done in [\d.]+ s \(resumed from step {saved}\)", resumed.stdout), resumed.stdout
    # it resumed the optimiser's state, not only the log line: a rerun from scratch gives the same
    # bytes (training is deterministic) but its first step is step 1
    assert first_steps_in(tmp_path / "first-steps") == [saved + 1]
    assert (folder / "evaluation.csv").read_bytes() == want


def test_a_failing_task_is_named_and_the_others_finish(chain, tmp_path):
    config = two_model_config(tmp_path)
    broken, other = (chain / "data/smoke" / MODELS / m for m in ("distribution_none", "compositional_single_1"))
    (broken / "manifest.json").unlink()
    for checkpoint in broken.glob("checkpoint_*.pt"):
        checkpoint.write_bytes(b"not a checkpoint")
    (other / "manifest.json").unlink()
    result = run_chain(chain, "--from", "05", "--to", "05", config=config, command="sweep")
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert result.returncode == 2 and len(errors) == 1 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert errors[0].startswith("error: 1 of 2 training task(s) failed: distribution_none: "), errors[0]
    assert "checkpoint is damaged" in errors[0]
    assert "train_model distribution_none: FAILED" in result.stdout
    assert (other / "manifest.json").exists()  # the other task finished
