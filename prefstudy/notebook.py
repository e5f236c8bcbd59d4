"""What every notebook does first: find the project root and load the config."""

from __future__ import annotations

import os
from pathlib import Path

from .config import StudyConfig, load_config

PROJECT_ROOT = Path(__file__).resolve().parent.parent


def open_study(config: str) -> StudyConfig:
    """Change to the project root (nbval starts kernels in ``notebooks/``) and load ``config``."""
    os.chdir(PROJECT_ROOT)
    os.environ.setdefault("MPLBACKEND", "agg")
    return load_config(config)
