"""User-facing errors: one line that names the file, the key and the fix."""

from __future__ import annotations


class PrefstudyError(Exception):
    """An error caused by the user's input (config, artifact, PDDL, trajectory file).

    The command line prints ``str(error)`` as one line, without a traceback.
    """


class ConfigError(PrefstudyError):
    """A config file has an unknown key, a wrong type or an out-of-range value."""


class ArtifactError(PrefstudyError):
    """An artifact is missing, stale or malformed."""


class PlanningError(PrefstudyError):
    """A planner failed, or a plan is invalid."""
