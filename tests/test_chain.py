"""The whole chain on configs/smoke.yaml through papermill, into a temporary folder."""

import json
import shutil

import pandas as pd
import pytest

from prefstudy.chain.pending import executed_name
from prefstudy.chain.publish import publishable
from prefstudy.chain.stages import STAGES, Stage, is_fresh, variant_names
from prefstudy.core.artifacts import read_manifest
from prefstudy.core.config import load_config
from prefstudy.core.errors import ArtifactError
from tests.conftest import PLANNER_CACHE, ROOT, run_chain


def test_every_stage_ran_and_recorded_its_summary(smoke_chain, monkeypatch):
    import pandas as pd

    tmp, _ = smoke_chain
    monkeypatch.setenv("PREFSTUDY_DATA", str(tmp / "data"))
    monkeypatch.setenv("PREFSTUDY_FIGURES", str(tmp / "figures"))
    config = load_config(ROOT / "configs/smoke.yaml")
    for spec in STAGES:
        for variant in variant_names(config, spec):
            assert (tmp / "runs/smoke" / executed_name(spec, variant)).is_file()
            assert is_fresh(config, spec.id, variant)
    domain = read_manifest("smoke", "01_pddl_domain")["summary"]
    assert domain == {"episodes": 1, "preferences": 27, "pddl_files": 85, "habitat_solution_skills": 11,
                      "habitat_unexplained_disagreements": 0}
    pool = read_manifest("smoke", "02_trajectory_pool")["summary"]
    assert pool["problems"] == 28 and pool["trajectories"] >= 10
    # every problem the chain planned came from the committed cache (else refresh it: tests/conftest.py)
    from tests.conftest import PLANNER_CACHE

    planned = {p.name for p in (tmp / "data/planner_cache").iterdir()} - {p.name for p in PLANNER_CACHE.iterdir()}
    assert not planned, f"the smoke chain planned {len(planned)} problem(s) the committed cache lacks: refresh it"
    assert (tmp / "figures/smoke/storyboard.png").stat().st_size > 10_000
    users = read_manifest("smoke", "03_simulated_users")["summary"]
    assert users["examples"] == pytest.approx(config.dataset.examples, rel=0.01)
    assert sum(users["preferences_per_split"].values()) == 27
    fit = users["calibration"]
    assert users["kappa"] == pytest.approx(fit["adopted"]["kappa"], abs=5e-4) and fit["adopted"]["choice_model"] == "three_outcome"
    assert set(fit["fits"]) == {"three_outcome", "boltzmann_two"} and len(fit["targets"]["sha256"]) == 64
    baselines = read_manifest("smoke", "04_targets_and_baselines")["summary"]
    assert baselines["PR_AOR_noise_free"] == 1.0
    tpr = baselines["Bayes_optimal_TPR"]
    assert tpr["none"] >= tpr["10"] >= tpr["1"] >= tpr["0.5"] > 1 / 27
    assert all(baselines["Bayes_optimal_TPR"][b] >= baselines["PR_TPR"][b] - 0.05 for b in tpr)
    for model in config.training.models:
        assert read_manifest("smoke", f"05_train_model/{model}")["summary"]["model"] == model
    table = read_manifest("smoke", "06_results_table")["summary"]
    assert table["models_trained"] == 11 and table["cells"] == 8 * 15  # the paper's models; ours sit in table1_extension
    assert "Compositional Single Target (ext.)" in (tmp / "data/smoke/06_results_table/table1_extension.md").read_text()
    closed = read_manifest("smoke", "08_closed_loop")["summary"]
    assert closed["validated_plans"] > 0
    # SymK plans the expected-cost problem over every plan, the pool's argmin over the pool's: never worse;
    # the agreement is the share of answered problems where the two objectives are equal (recomputed here)
    sample = pd.read_csv(tmp / "data/smoke/08_closed_loop/symk_sample.csv")
    answered = sample[~sample["timed out"].astype(bool)]
    assert len(answered) > 0 and (answered["SymK objective"] <= answered["pool argmin objective"] + 1e-9).all()
    agree = (answered["SymK objective"] - answered["pool argmin objective"]).abs() < 1e-9
    assert closed["symk_agreement"] == round(float(agree.mean()), 3)
    assert set(closed["expected_le_map"]) == {"none", "10", "1", "0.5"}


def test_trained_models_respect_the_bayes_ceiling(smoke_chain):
    """Trained-model metrics, with a tolerance: TPR <= AOR, and no model beats the Bayes-optimal
    predictor by more than sampling noise."""
    import pandas as pd

    tmp, _ = smoke_chain
    cells = pd.read_csv(tmp / "data/smoke/06_results_table/table1.csv", dtype={"beta_eval": str})
    tpr = cells[cells.metric == "TPR"].set_index(["model", "beta_eval"]).estimate
    aor = cells[cells.metric == "AOR"].set_index(["model", "beta_eval"]).estimate
    assert (tpr <= aor + 1e-12).all()
    for (model, beta_eval), value in tpr.items():
        assert value <= tpr["Bayes-optimal", beta_eval] + 0.05, (model, beta_eval)
    assert (tmp / "figures/smoke/table1.tex").read_text().startswith("\\begin{tabular}")
    assert (tmp / "figures/smoke/table1_heatmap.png").stat().st_size > 10_000
    assert not list((ROOT / "notebooks").glob("*.ipynb.tmp*"))


def test_each_preferences_optimal_plan_is_the_pools_best_for_it(smoke_chain):
    from prefstudy.planning.pool import load_pool
    from prefstudy.planning.preferences import cost_matrix, preference_space

    tmp, _ = smoke_chain
    config = load_config(ROOT / "configs/smoke.yaml")
    space = preference_space(config)
    pool = load_pool(tmp / "data/smoke/02_trajectory_pool/trajectory_pool.json")
    costs = cost_matrix(pool.feature_matrix(space), space)
    for e, optimal in enumerate(pool.optimal):
        mine = pool.episode_index == e
        for p, t in enumerate(optimal):
            assert costs[t, p] == pytest.approx(costs[mine, p].min()), space.label(p)


def test_second_run_skips_fresh_stages_and_force_reruns(chain):
    tmp = chain
    again = run_chain(tmp, "--to", "01")
    assert again.returncode == 0 and "01] pddl_domain: up to date, skipped" in again.stdout
    forced = run_chain(tmp, "--to", "01", "--force")
    assert forced.returncode == 0 and "01] pddl_domain: done" in forced.stdout


def test_bad_stage_range_is_one_line(chain):
    tmp = chain
    bad = run_chain(tmp, "--from", "09")
    assert bad.returncode == 2 and "--from 09: no such stage" in bad.stderr and "Traceback" not in bad.stderr


def test_published_notebook_has_no_papermill_metadata(smoke_chain):
    tmp, _ = smoke_chain
    executed = json.loads((tmp / "runs/smoke/01_pddl_domain.ipynb").read_text())
    assert "papermill" in executed["metadata"]
    clean = publishable(executed)
    assert "papermill" not in clean["metadata"]
    assert all("papermill" not in c["metadata"] for c in clean["cells"])
    assert not any("injected-parameters" in c["metadata"].get("tags", []) for c in clean["cells"])
    counts = [c["execution_count"] for c in clean["cells"] if c["cell_type"] == "code"]
    assert counts == list(range(1, len(counts) + 1))


def test_stage_refuses_to_start_without_upstream(isolated):
    config = load_config(ROOT / "configs/smoke.yaml")
    with pytest.raises(ArtifactError, match="run stage 01_pddl_domain first"):
        Stage.open(config, "02_trajectory_pool")


def test_the_experimenter_model_predicts_in_its_own_process_as_in_this_one(smoke_model):
    """The query page's learned model, served by a child process, gives the marginals and MAP the
    same model gives when loaded here."""
    import numpy as np
    import torch

    from prefstudy.session.model_process import _load_model, model_predictor

    config, space, pool, models = smoke_model
    served = model_predictor(config, space, pool, models, "compositional_single_1")
    queries, choices = np.array([[[0, 1], [2, 3], [1, 4]]]), np.array([[0, 2, 1]])
    name, marginals, preference = served(queries, choices)
    threads = torch.get_num_threads()
    here = _load_model(config, space, pool, models, "compositional_single_1")(queries, choices)
    torch.set_num_threads(threads)
    served.close()
    assert name == here[0] == "compositional_single_1" and preference == here[2]
    assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(marginals, here[1]))


OTHER_BETAS = """
# the smoke run on another noise set
seed: 0
episodes: {count: 1, seed: 0}
planner: {top_k: 2, workers: 2}
users: {betas: [20, 2], kappa: 1.0}  # kappa is fitted to the paper's PR column, at its betas only
dataset: {examples: 6000}
training:
  embedding: 8
  hidden: 8
  choice_embedding: 4
  mlp: 32
  batch_sizes: [256]
  learning_rates: [0.003]
  max_epochs: 1
  models: [single_none, single_20, distribution_2, noisy_distribution_20]
"""


def test_the_chain_runs_through_06_on_another_beta_set_and_labels_it_by_its_own(tmp_path):
    """β labels, orders and columns come from users.betas (here 20 and 2), not from the paper's
    10, 1, 0.5: Table I's rows and columns, its markdown and its LaTeX."""
    config = tmp_path / "betas_20_2.yaml"
    config.write_text(OTHER_BETAS)
    shutil.copytree(PLANNER_CACHE, tmp_path / "data/planner_cache")
    result = run_chain(tmp_path, "--to", "06", config=config)
    assert result.returncode == 0, result.stderr[-3000:]
    folder = tmp_path / "data/betas_20_2/06_results_table"
    cells = pd.read_csv(folder / "table1.csv", dtype={"beta_eval": str, "beta_train": str})
    assert list(dict.fromkeys(cells.beta_eval)) == ["none", "20", "2"]
    assert list(dict.fromkeys(cells.model))[:8] == ["single_none", "single_20", "single_2", "distribution_none", "distribution_20",
                                                    "distribution_2", "noisy_distribution_20", "noisy_distribution_2"]
    trained = cells[cells.model.isin(["single_none", "single_20", "distribution_2", "noisy_distribution_20"])]
    assert trained.estimate.notna().all() and cells[cells.model == "single_2"].estimate.isna().all()
    markdown = (folder / "table1.md").read_text()
    assert "Noisy Distribution‡ β_train=20 | Noisy Distribution‡ β_train=2 | PR" in markdown
    assert [line.split("|")[2].strip() for line in markdown.splitlines()[2:]] == ["∅", "20", "2"] * 2
    latex = (folder / "table1.tex").read_text()
    assert r"$\beta_{eval}=20$" in latex and latex.count(r"\midrule") == 2  # after the header and after the 3 TPR rows
