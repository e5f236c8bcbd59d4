"""The package's layers point only down: each subpackage imports only itself and the layers below
it, function-local imports included; the roof (chain) is imported by nothing."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "prefstudy"
# Bottom to top. core: config, artifacts, errors (the ground floor); chain: runner, sweep, CLI (the roof).
LAYERS = ("core", "planning", "data", "measures", "learning", "evaluation", "session", "chain")


def imported_subpackages(source: str, module: tuple[str, ...]) -> list[tuple[str, int]]:
    """The subpackages of prefstudy that a module imports, with the line: relative imports
    resolved against ``module`` (its path inside the package, e.g. ``("session", "query")``),
    absolute ones (``import prefstudy.x``, ``from prefstudy.x import y``); ``from .. import x``
    names subpackage ``x``. The package root's ``__version__`` is not a subpackage."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(module[:-1])[: len(module) - node.level]
                if len(module) - node.level < 0:
                    found.append(("<above the package>", node.lineno))
                    continue
                parts = base + (node.module.split(".") if node.module else [])
            else:
                parts = (node.module or "").split(".")
                if parts[0] != "prefstudy":
                    continue
                parts = parts[1:]
            names = [parts[0]] if parts else [a.name for a in node.names if a.name != "__version__"]
            found += [(name, node.lineno) for name in names]
        elif isinstance(node, ast.Call) and _callee(node) in ("import_module", "__import__") and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            name = node.args[0].value  # a module imported by name at run time: 'prefstudy.x.y' or '..x.y'
            level = len(name) - len(name.lstrip("."))
            parts = name.lstrip(".").split(".")
            if level:
                found.append(((list(module[:-1])[: len(module) - level] + parts)[0], node.lineno))
            elif parts[0] == "prefstudy":
                found.append((parts[1] if len(parts) > 1 else "<the package>", node.lineno))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                parts = alias.name.split(".")
                if parts[0] == "prefstudy":
                    found.append((parts[1] if len(parts) > 1 else "<the package>", node.lineno))
    return found


def _callee(call: ast.Call) -> str:
    return call.func.attr if isinstance(call.func, ast.Attribute) else call.func.id if isinstance(call.func, ast.Name) else ""


def violations() -> list[str]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = path.relative_to(PACKAGE).with_suffix("").parts
        if len(module) == 1:  # __init__ and __main__ at the root: the entry point, above every layer
            continue
        layer = module[0]
        assert layer in LAYERS, f"{path}: subpackage {layer!r} has no place in LAYERS"
        for target, line in imported_subpackages(path.read_text(), module):
            if target not in LAYERS or LAYERS.index(target) > LAYERS.index(layer):
                out.append(f"{path.relative_to(PACKAGE.parent)}:{line}: {layer} imports {target}")
    return out


def test_every_import_points_down():
    assert violations() == []


def test_the_roof_is_imported_only_by_the_entry_point():
    main = (PACKAGE / "__main__.py").read_text()
    assert [t for t, _ in imported_subpackages(main, ("__main__",))] == ["chain"]
    for path in PACKAGE.rglob("*.py"):
        module = path.relative_to(PACKAGE).with_suffix("").parts
        if module[0] != "chain" and len(module) > 1:
            assert "chain" not in [t for t, _ in imported_subpackages(path.read_text(), module)], path


@pytest.mark.parametrize("source, target", [
    ("def f():\n    from ..chain.runner import run_chain\n", "chain"),  # function-local
    ("from .. import chain\n", "chain"),
    ("import prefstudy.chain.runner\n", "chain"),
    ("from prefstudy.evaluation.table import number\n", "evaluation"),
    ("import os, prefstudy.session as s\n", "session"),
    ("import importlib\nrunner = importlib.import_module('prefstudy.chain.runner')\n", "chain"),  # by name, at run time
    ("from importlib import import_module\nm = import_module('..session.query', __package__)\n", "session"),
    ("m = __import__('prefstudy.evaluation.table')\n", "evaluation"),
])
def test_each_way_up_is_seen(source, target):
    assert [t for t, _ in imported_subpackages(source, ("learning", "train"))] == [target]


def test_imports_within_a_layer_and_the_version_are_allowed():
    source = "from .model import PreferenceNet\nfrom .. import __version__\nfrom ..core.errors import ConfigError\nimport os\n"
    assert [t for t, _ in imported_subpackages(source, ("learning", "train"))] == ["learning", "core"]


def test_every_function_fits_in_the_head():
    """No function of the package is 60 lines or longer (docstring included): a longer one is cut
    into named pieces."""
    long = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 >= 60:
                long.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert long == []


# Classes of 60 lines or longer that are not split yet, each with why; the test below fails when one
# of them is split (take it off the list) or another grows this long (split it).
# learning/model.py is a training source: splitting its classes changes the training code's hash, and
# every Table I checkpoint would then be another run's; they are split once that sweep is done
TRAINING_SOURCE = "a torch module of a training source (see above)"
LONG_CLASSES = {
    "prefstudy/chain/stages.py:Stage": "the stage's open/finish protocol; not split yet",
    "prefstudy/core/config.py:TrainingConfig": "a config dataclass: one field and its prose per key",
    "prefstudy/learning/model.py:TrajectoryEncoder": TRAINING_SOURCE,
    "prefstudy/learning/model.py:PreferenceNet": TRAINING_SOURCE,
    "prefstudy/learning/model.py:CompositionalPreferenceNet": TRAINING_SOURCE,
    "prefstudy/planning/planner.py:SymKPlanner": "the planner's process protocol; not split yet",
    "prefstudy/session/model_process.py:ModelLink": "the model process's connection protocol; not split yet",
}


def long_classes(root=PACKAGE) -> dict[str, int]:
    """Every class of the package 60 lines or longer (docstring included): 'path:name' -> lines."""
    found = {}
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and node.end_lineno - node.lineno + 1 >= 60:
                found[f"{path.relative_to(root.parent).as_posix()}:{node.name}"] = node.end_lineno - node.lineno + 1
    return found


def test_every_class_fits_in_the_head_or_is_listed_with_why():
    """No class of the package is 60 lines or longer (as for functions), but the few listed in
    LONG_CLASSES; the list is exact, so a split class leaves it and a new long one fails."""
    found = long_classes()
    assert sorted(set(found) - set(LONG_CLASSES)) == [], {k: v for k, v in found.items() if k not in LONG_CLASSES}
    assert sorted(set(LONG_CLASSES) - set(found)) == [], "split since: take them off LONG_CLASSES"


def test_the_class_rule_sees_a_long_class(tmp_path):
    package = tmp_path / "prefstudy"
    (package / "session").mkdir(parents=True)
    (package / "session" / "page.py").write_text("class Page:\n" + "    x = 1\n" * 59 + "\nclass Short:\n    y = 2\n")
    assert long_classes(package) == {"prefstudy/session/page.py:Page": 60}
