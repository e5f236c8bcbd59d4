"""What a visit's URL selects: its query string selects, it never names a file.

``?session=<id>`` resumes a saved session (its answers are kept; the next query is the first
unanswered one), no ``session`` starts a new one, ``?config=X`` reads another run's artifacts
(``X`` the name of a config of this repository, ``configs/X.yaml``, which may also be written
so; its stages 02, 03 and 05 must have run), ``?experimenter=1`` shows the experimenter's panel
and marks a new session ``mode: experimenter`` (excluded from scoring and export). A visit the
page cannot serve (a link that selects nothing here, a session that cannot be read or
continued, a page that fails) is a :class:`PageRefusal`: one sentence for the visitor, one line
for the experimenter's terminal.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qs

from ..core.artifacts import PROJECT_ROOT
from ..core.errors import ArtifactError, PrefstudyError
from .files import session_path

LINK_NOT_VALID = "This link is not valid: please ask the experimenter for a new one."
CANNOT_CONTINUE = "This session cannot continue: {}. Please tell the experimenter."


@dataclass(frozen=True)
class PageRefusal:
    """A visit the page does not serve.

    Attributes:
        visitor: the one sentence the visitor reads (no path, no id, no traceback).
        terminal: the one line for the experimenter's terminal: the URL's key or the file, and the fix.
    """

    visitor: str
    terminal: str


def config_names(root: Path = PROJECT_ROOT) -> tuple[str, ...]:
    """The studies a URL may select with ``?config=``: the names of ``configs/*.yaml`` under ``root``."""
    return tuple(sorted(path.stem for path in (Path(root) / "configs").glob("*.yaml")))


def url_config(value: str, default: str, root: Path = PROJECT_ROOT) -> str | None:
    """The config file that a URL's ``?config=`` value selects, or None when it selects none.

    Args:
        value: a config's name (``smoke``), or ``configs/<name>.yaml``; nothing else.
        default: the notebook's own config (relative to ``root``), returned as it is when
            ``value`` selects that file (its page material is read ahead under that key).
        root: the project's root, whose ``configs/`` holds the configs.
    """
    name = value.removeprefix("configs/").removesuffix(".yaml")
    if name not in config_names(root) or value not in (name, f"configs/{name}.yaml"):
        return None
    path = Path(root) / "configs" / f"{name}.yaml"
    return default if (Path(root) / default).resolve() == path.resolve() else str(path)


def url_selection(query: dict[str, list[str]], config: str) -> tuple[str, PageRefusal | None]:
    """The config file that the URL's parsed ``query`` selects (``config``, the notebook's own,
    when it names none), and why the URL selects nothing this page serves, or None."""
    chosen = config
    if "config" in query:
        value = query["config"][0]
        chosen = url_config(value, config)
        if chosen is None:
            examples = ", ".join(n for n in ("default", "smoke") if n in config_names()) or "default"
            return config, PageRefusal(LINK_NOT_VALID, f"page URL: key 'config': {value[:80]!r} is not a config name; give a "
                                                       f"name of configs/ (e.g. {examples}), or leave config out for the page's own")
    if query.get("session", [""])[0]:  # ?session= with no id starts a new session, as no key does
        try:
            session_path(Path("."), query["session"][0])
        except ArtifactError as error:
            return chosen, PageRefusal(LINK_NOT_VALID, f"page URL: key 'session': {str(error)[:200]}; give the id of a saved session")
    if chosen != config:  # another study than the notebook's: it must have run here
        from .material import page_inputs

        try:
            page_inputs(chosen)
        except PrefstudyError as error:
            return chosen, PageRefusal(LINK_NOT_VALID, f"page URL: key 'config': {error}")
    return chosen, None


def page_settings(config: str, session: str) -> dict:
    """The notebook's parameters, overridden by the served page's URL query string (Voilà puts
    it in the kernel's ``QUERY_STRING``): ``config`` (the study's config file), ``session``,
    ``experimenter``, and ``refusal``: None, or the :class:`PageRefusal` of a URL that selects
    nothing the page serves (a config that is not a name of ``configs/`` or has not run, a
    session id that is not one), with ``config`` then the notebook's own and no session.

    In a kernel Voilà pre-started (``--preheat_kernel``, ``make session``'s pool), this is where it
    waits for its visitor: everything before (the interpreter, the imports, notebook 09's
    :func:`~prefstudy.session.material.page_material`) is done ahead."""
    try:
        from voila.utils import wait_for_request
    except ImportError:  # outside Voilà's environment (a test, a terminal)
        pass
    else:
        wait_for_request()  # returns at once unless the kernel was pre-started
    query = parse_qs(os.environ.get("QUERY_STRING", ""), keep_blank_values=True)
    chosen, refusal = url_selection(query, config)
    return {"config": chosen if refusal is None else config, "session": "" if refusal else query.get("session", [session])[0],
            "experimenter": query.get("experimenter", [""])[0] in ("1", "true", "yes"), "refusal": refusal}
