import subprocess
import sys

import pytest

from prefstudy.core.config import load_config
from prefstudy.core.errors import ConfigError
from tests.conftest import ROOT


def test_shipped_configs_load():
    """Every config under configs/ loads (a key renamed in the code would refuse an old one),
    under the name of its file; smoke, default and paper keep the paper's three sub-preferences."""
    paths = sorted((ROOT / "configs").glob("*.yaml"))
    assert len(paths) >= 31
    for path in paths:
        assert load_config(path).name == path.stem, path.name
    for name in ("smoke", "default", "paper"):
        assert len(load_config(ROOT / "configs" / f"{name}.yaml").preferences) == 3


@pytest.mark.parametrize(
    "text, message",
    [
        ("planner:\n  top_kk: 3\n", "unknown key 'planner.top_kk'; allowed keys: name, top_k"),
        ("bogus: 1\n", "unknown key 'bogus'"),
        ("planner:\n  top_k: three\n", "key 'planner.top_k': expected int, got 'three'"),
        ("planner:\n  top_k: 0\n", "key 'planner.top_k': 0 must be >= 1"),
        ("planner:\n  timeout_s: 0\n", "key 'planner.timeout_s': 0.0 must be > 0"),
        ("planner:\n  name: optic\n", "key 'planner.name': 'optic' is not one of symk"),
        ("episodes:\n  initially_open: [[cab_push_point_9]]\n", "unknown receptacle 'cab_push_point_9'"),
        ("preferences:\n  x:\n    feature: nope\n    values: {a: 1.0}\n", "'nope' is not one of receptacles_open"),
        ("preferences:\n  x:\n    feature: receptacles_open\n    values: {a: 2.0}\n", "must lie in [-1, 1]"),
        ("planner: [1, 2]\n", "key 'planner': expected a mapping"),
        ("training:\n  max_epochs_by_architecture: {sett: 12}\n",
         "key 'training.max_epochs_by_architecture.sett': not an architecture; use one of concat, set, compositional"),
        ("training:\n  max_epochs_by_architecture: {set: 0}\n", "key 'training.max_epochs_by_architecture.set': 0.0 must be > 0"),
        ("name: other\n", "unknown key 'name'"),
        ("planner: {top_k: [\n", "not valid YAML"),
    ],
)
def test_bad_config_names_file_and_key(write_config, text, message):
    path = write_config(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert str(path) in str(info.value)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        load_config(tmp_path / "nope.yaml")


def test_cli_reports_one_line_without_traceback(write_config):
    path = write_config("planner:\n  top_k: -1\n")
    run = subprocess.run([sys.executable, "-m", "prefstudy", "run", "--config", str(path)],
                         capture_output=True, text=True, cwd=ROOT)
    assert run.returncode == 2
    assert run.stderr.strip().count("\n") == 0
    assert "planner.top_k" in run.stderr and "Traceback" not in run.stderr


def test_manifest_sections_keep_each_heads_value_order():
    import json

    from prefstudy.core.config import StudyConfig

    section = json.loads(json.dumps(StudyConfig(name="x").section("preferences"), sort_keys=True))
    assert [v for v, _ in section["receptacle_final_state"]["values"]] == ["closed", "open", "no_preference"]
    assert [v for v, _ in section["subtask_order"]["values"]] == ["bowl_first", "fruit_first", "no_preference"]


def test_the_ground_floor_names_the_kitchen_as_the_planning_layer_does():
    from prefstudy.core.config import FEATURE_NAMES, RECEPTACLE_NAMES
    from prefstudy.planning.features import FEATURES
    from prefstudy.planning.kitchen import RECEPTACLES

    assert FEATURE_NAMES == tuple(FEATURES) and RECEPTACLE_NAMES == RECEPTACLES


def core_imports_of_the_package(source: str) -> list[str]:
    """What a module of prefstudy/core imports of the package outside core, as written: a
    relative import that climbs out of core (``from .. import x``, ``from ..planning import x``)
    or an absolute one (``import prefstudy.x``, ``from prefstudy.x import y``). The package's
    ``__version__`` (its root's only content) is allowed."""
    import ast

    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.level >= 2:
            names = [a.name for a in node.names]
            if node.level > 2 or node.module is not None or names != ["__version__"]:
                found.append(f"from {'.' * node.level}{node.module or ''} import {', '.join(names)}")
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "prefstudy":
            found.append(f"from {node.module} import ...")
        elif isinstance(node, ast.Import):
            found += [f"import {a.name}" for a in node.names if a.name.split(".")[0] == "prefstudy"]
    return found


def test_the_ground_floor_imports_nothing_else_of_the_package():
    from pathlib import Path

    core = Path(__file__).resolve().parent.parent / "prefstudy/core"
    assert {path.name: core_imports_of_the_package(path.read_text()) for path in core.glob("*.py")} == \
        {path.name: [] for path in core.glob("*.py")}
    # each way out of core is caught, inside a function too
    for escape in ("from .. import planning", "from ..planning import kitchen", "from ... import x", "import prefstudy.planning",
                   "import prefstudy", "from prefstudy.planning.kitchen import FEATURES", "import os, prefstudy.data as d"):
        assert core_imports_of_the_package(f"def f():\n    {escape}\n") != [], escape
    assert core_imports_of_the_package("from .. import __version__\nfrom .errors import ConfigError\nimport os\n") == []


def test_a_training_seed_retrains_on_the_same_data(write_config):
    """training.seed changes only the training runs' seed: the data sections stay the study's."""
    from prefstudy.core.config import load_config

    plain = load_config(write_config("seed: 3\n", "plain"))
    seeded = load_config(write_config("seed: 3\ntraining:\n  seed: 1\n", "seeded"))
    assert plain.training_seed == 3 and seeded.training_seed == 1
    assert all(plain.section(s) == seeded.section(s) for s in ("seed", "episodes", "users", "dataset"))


def test_every_key_of_every_section_has_its_prose():
    """Each config key is described in its section's docstring, as ``key``: the config is its
    own documentation."""
    import dataclasses as dc

    from prefstudy.core import config as c

    missing = [f"{cls.__name__}.{f.name}" for cls in (c.EpisodesConfig, c.SubPreferenceConfig, c.PlannerConfig, c.UsersConfig,
                                                     c.DatasetConfig, c.TrainingConfig, c.ActiveConfig, c.ClosedLoopConfig)
               for f in dc.fields(cls) if f"``{f.name}``" not in " ".join((cls.__doc__ or "").split())]
    assert missing == []
