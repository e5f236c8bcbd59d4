"""What every notebook does first: find the project root, load the config, check the
notebook's parameters."""

from __future__ import annotations

import ast
import os
from typing import Any

from ..core.artifacts import PROJECT_ROOT
from ..core.config import StudyConfig, load_config
from ..core.errors import ConfigError
from ..core.lifetime import kernel_dies_with_its_child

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
    kernel_dies_with_its_child()
    os.environ.setdefault("MPLBACKEND", "agg")
    show_tables_whole()
    show_figures_inline()
    if namespace is not None:
        _EFFECTIVE.clear()
        _EFFECTIVE.update(check_parameters(list(namespace.get("In", [])), namespace))
    return load_config(config)


def _kernel_shell():
    """The IPython kernel's shell, or None outside a kernel (a terminal, a test)."""
    try:
        from IPython import get_ipython
    except ImportError:
        return None
    shell = get_ipython()
    return shell if shell is not None and hasattr(shell, "kernel") else None


def frame_html(frame) -> str:
    """A DataFrame as a notebook shows it: every number written by
    :func:`prefstudy.evaluation.table.number`, missing values as "--", and no 0, 1, 2, ...
    index column beside a table that carries its own keys as columns."""
    from ..evaluation.table import number

    return frame.to_html(index=not _plain_index(frame), float_format=number, na_rep="--", max_rows=None, max_cols=None,
                         notebook=True, border=0)


def _plain_index(frame) -> bool:
    import pandas as pd

    return isinstance(frame.index, pd.RangeIndex) and frame.index.start == 0 and frame.index.step == 1 and frame.index.name is None


def show_tables_whole() -> None:
    """Every DataFrame a notebook shows is shown whole: no row or column cut to "…", no cell
    text cut short (the notebooks' tables are at most a few hundred rows), numbers in the one
    format of every table; in a kernel, through :func:`frame_html`."""
    import pandas as pd

    from ..evaluation.table import number

    pd.set_option("display.max_rows", 1000)
    pd.set_option("display.min_rows", 1000)
    pd.set_option("display.max_columns", None)
    pd.set_option("display.max_colwidth", None)
    pd.set_option("display.width", None)
    pd.set_option("display.float_format", number)
    shell = _kernel_shell()
    if shell is not None:
        shell.display_formatter.formatters["text/html"].for_type(pd.DataFrame, frame_html)


def show_figures_inline() -> None:
    """Figures appear under the cell that draws them (``plt.show()``), at twice the screen's
    resolution so that they stay sharp on a high-DPI screen, also in a kernel the chain started
    with ``MPLBACKEND=agg``; outside a kernel nothing changes (headless runs stay headless)."""
    shell = _kernel_shell()
    if shell is None:
        return
    shell.run_line_magic("matplotlib", "inline")
    from matplotlib_inline.backend_inline import set_matplotlib_formats

    set_matplotlib_formats("retina")


def progress(desc: str, unit: str):
    """A progress bar that shows in a terminal and stays out of a notebook's outputs (tqdm's
    ``disable=None``: off where stderr is not a terminal, as in a kernel)."""
    from tqdm import tqdm

    return tqdm(desc=desc, unit=unit, disable=None)


def summary_text(summary: dict[str, Any]) -> str:
    """A stage's summary as a reader reads it: one "key: value" line per entry, a nested
    dict on one line as "k = v · k = v" (what nbval compares, so it must be stable)."""
    def value(v: Any) -> str:
        if isinstance(v, dict):
            return " · ".join(f"{k} = {value(x)}" for k, x in v.items())
        if isinstance(v, (list, tuple)):
            return ", ".join(map(value, v))
        return str(v)

    width = max((len(str(k)) for k in summary), default=0)
    return "\n".join(f"{str(k).replace('_', ' '):<{width}}  {value(v)}" for k, v in summary.items())


def current_parameters() -> dict[str, Any] | None:
    """The parameters :func:`open_study` checked in this kernel (None outside a notebook)."""
    return dict(_EFFECTIVE) if _EFFECTIVE else None
