"""What every notebook does first: find the project root and load the config."""

from __future__ import annotations

import os

from .artifacts import PROJECT_ROOT
from .config import StudyConfig, load_config


def open_study(config: str) -> StudyConfig:
    """Change to the project root (nbval starts kernels in ``notebooks/``) and load ``config``."""
    os.chdir(PROJECT_ROOT)
    os.environ.setdefault("MPLBACKEND", "agg")
    return load_config(config)
