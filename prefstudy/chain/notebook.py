"""What every notebook does first: find the project root, load the config, check the
notebook's parameters."""

from __future__ import annotations

import ast
import os
from typing import Any

from .artifacts import PROJECT_ROOT
from .config import StudyConfig, load_config
from .errors import ConfigError

_EFFECTIVE: dict[str, Any] = {}


def _assigned(source: str) -> list[str]:
    try:
        body = ast.parse(source).body
    except SyntaxError:
        return []
    names = []
    for node in body:
        targets = [node.target] if isinstance(node, ast.AnnAssign) else node.targets if isinstance(node, ast.Assign) else []
        names += [t.id for t in targets if isinstance(t, ast.Name)]
    return names


def check_parameters(history: list[str], namespace: dict[str, Any]) -> dict[str, Any]:
    """The notebook's effective parameters, refusing any that it does not declare.

    Args:
        history: the cells executed so far (IPython's ``In``): the first is the notebook's
            ``parameters`` cell; papermill's injected cell starts with ``# Parameters``.
        namespace: the kernel's globals.

    Raises:
        ConfigError: for a parameter the notebook does not have (e.g. a misspelt ``-p conifg``).
    """
    cells = [c for c in history if c.strip()]
    if not cells:
        return {}
    declared = _assigned(cells[0])
    for cell in cells[1:]:
        if cell.lstrip().startswith("# Parameters"):
            unknown = [n for n in _assigned(cell) if n not in declared]
            if unknown:
                raise ConfigError(f"notebook parameter '{unknown[0]}' is unknown; this notebook's parameters: {', '.join(declared)}")
    return {name: namespace[name] for name in declared if name in namespace}


def open_study(config: str, namespace: dict[str, Any] | None = None) -> StudyConfig:
    """Change to the project root (nbval starts kernels in ``notebooks/``), check the
    notebook's parameters (pass ``globals()``) and load ``config``. The effective parameters
    become part of the stage's identity (:meth:`prefstudy.chain.stages.Stage.open`)."""
    os.chdir(PROJECT_ROOT)
    os.environ.setdefault("MPLBACKEND", "agg")
    show_tables_whole()
    if namespace is not None:
        _EFFECTIVE.clear()
        _EFFECTIVE.update(check_parameters(list(namespace.get("In", [])), namespace))
    return load_config(config)


def show_tables_whole() -> None:
    """Every DataFrame a notebook shows is shown whole: no row or column cut to "…", no cell
    text cut short (the notebooks' tables are at most a few hundred rows)."""
    import pandas as pd

    pd.set_option("display.max_rows", 1000)
    pd.set_option("display.min_rows", 1000)
    pd.set_option("display.max_columns", None)
    pd.set_option("display.max_colwidth", None)
    pd.set_option("display.width", None)


def current_parameters() -> dict[str, Any] | None:
    """The parameters :func:`open_study` checked in this kernel (None outside a notebook)."""
    return dict(_EFFECTIVE) if _EFFECTIVE else None
