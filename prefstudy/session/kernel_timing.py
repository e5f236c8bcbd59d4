"""The page server's own timings, written by each page kernel: an IPython extension that does
nothing unless ``$PREFSTUDY_KERNEL_TIMING`` names a folder, so a page served without it pays
nothing (the extension is not even loaded: :func:`timing_environment` is what loads it).

With it, each kernel appends one JSON object a line to ``<folder>/kernel-<pid>.jsonl``:

- ``{"event": "click", "t": s, "sent": s | null, "comm": id, "method": ..., "event_name": ...}``:
  a widget message received (``t``: the kernel starts handling it; ``sent``: the sender's
  ``date`` header, the same clock on one machine), and then
  ``{"event": "handled", "t": s, "bytes": n}`` when its handler has returned (``bytes``: the
  widget updates it sent, buffers included);
- ``{"event": "state", "t": s, "step": ..., "query": n | null, "session": id}``: the page's
  hidden state (the ``page-state`` span every screen writes last) handed to the kernel's IOPub
  socket, i.e. the new screen's message leaving the kernel;
- ``{"event": "visitor", "t": s}``: a pre-started kernel's visitor arrived (Voilà's
  ``wait_for_request`` returned); ``{"event": "cell", "t0": s, "t1": s}``: a notebook cell ran.

Times are Unix seconds (``time.time()``). :func:`read_timings` reads a folder back, and
:func:`sessions_timed` joins each click to the screen it led to.
"""

from __future__ import annotations

import functools
import inspect
import json
import os
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

TIMING_ENV = "PREFSTUDY_KERNEL_TIMING"
STATE = re.compile(r"class='page-state'[^>]*?data-step='(\w+)'")
ATTRIBUTE = "data-{}='([^']*)'"
KERNEL_CONFIG = "c.InteractiveShellApp.extensions = ['prefstudy.session.kernel_timing']\n"


def timing_environment(folder: Path) -> dict[str, str]:
    """The environment variables that make a page server's kernels write their timings into
    ``folder``: this extension named in the kernels' IPython profile (a profile folder of its
    own under ``folder``, so no user's profile changes) and the folder itself."""
    profile = Path(folder) / "ipython" / "profile_default"
    profile.mkdir(parents=True, exist_ok=True)
    (profile / "ipython_kernel_config.py").write_text(KERNEL_CONFIG)
    return {"IPYTHONDIR": str(Path(folder) / "ipython"), TIMING_ENV: str(folder)}


class TimingLog:
    """One kernel's timing file, written a line at a time (a kernel killed mid-session keeps
    every line before)."""

    def __init__(self, folder: Path) -> None:
        self._file = open(Path(folder) / f"kernel-{os.getpid()}.jsonl", "a", buffering=1, encoding="utf-8")
        self._lock = threading.Lock()  # the kernel's drawing thread may send too
        self.bytes = 0

    def write(self, **record) -> None:
        with self._lock:
            self._file.write(json.dumps(record) + "\n")


def _sent_at(message: dict) -> float | None:
    """The sender's ``date`` header as Unix seconds, or None."""
    from datetime import datetime

    date = message.get("header", {}).get("date")
    try:
        return date.timestamp() if hasattr(date, "timestamp") else datetime.fromisoformat(str(date).replace("Z", "+00:00")).timestamp()
    except ValueError:
        return None


def _page_state(content) -> dict | None:
    """``{"step", "query", "session"}`` of a widget update that writes the page's hidden state, else None."""
    data = content.get("data", {}) if isinstance(content, dict) else {}
    value = data.get("state", {}).get("value") if data.get("method") == "update" else None
    found = STATE.search(value) if isinstance(value, str) else None
    if found is None:
        return None
    query, session = (re.search(ATTRIBUTE.format(name), value) for name in ("query", "session"))
    return {"step": found.group(1), "query": int(query.group(1)) if query else None, "session": session.group(1) if session else None}


def _wrap_comm(kernel, log: TimingLog) -> None:
    """Time every widget message the kernel handles (a click is one)."""
    handle = kernel.shell_handlers["comm_msg"]

    @functools.wraps(handle)
    def timed(stream, idents, message):
        data = message.get("content", {}).get("data", {})
        log.bytes = 0
        log.write(event="click", t=time.time(), sent=_sent_at(message), comm=message.get("content", {}).get("comm_id"),
                  method=data.get("method"), event_name=(data.get("content") or {}).get("event"))
        result = handle(stream, idents, message)
        log.write(event="handled", t=time.time(), bytes=log.bytes)
        return result

    kernel.shell_handlers["comm_msg"] = timed


def _wrap_send(kernel, log: TimingLog) -> None:
    """Time the page-state message handed to IOPub, and count the bytes of widget updates."""
    session = kernel.session
    send = session.send

    @functools.wraps(send)
    def timed(stream, msg_or_type, content=None, *args, **kwargs):
        result = send(stream, msg_or_type, content, *args, **kwargs)
        if msg_or_type == "comm_msg" and stream is kernel.iopub_socket:
            buffers = kwargs.get("buffers") or ()
            log.bytes += len(json.dumps(content, default=str)) + sum(memoryview(b).nbytes for b in buffers)
            state = _page_state(content)
            if state is not None:
                log.write(event="state", t=time.time(), **state)
        return result

    session.send = timed


def _wrap_cells(kernel, log: TimingLog) -> None:
    """Time each notebook cell Voilà runs, and a pre-started kernel's wait for its visitor."""
    execute = kernel.shell_handlers["execute_request"]

    @functools.wraps(execute)
    async def timed(stream, idents, message):
        started = time.time()
        result = execute(stream, idents, message)
        if inspect.isawaitable(result):
            result = await result
        log.write(event="cell", t0=started, t1=time.time())
        return result

    kernel.shell_handlers["execute_request"] = timed
    try:
        import voila.utils as voila_utils
    except ImportError:  # a kernel outside Voilà's environment has no visitor to wait for
        return
    wait = voila_utils.wait_for_request

    @functools.wraps(wait)
    def waited(*args, **kwargs):
        result = wait(*args, **kwargs)
        log.write(event="visitor", t=time.time())
        return result

    voila_utils.wait_for_request = waited


def load_ipython_extension(ip) -> None:
    """IPython's entry point: install the timers when ``$PREFSTUDY_KERNEL_TIMING`` names a folder."""
    folder = os.environ.get(TIMING_ENV)
    kernel = getattr(ip, "kernel", None)
    if not folder or kernel is None:
        return
    log = TimingLog(Path(folder))
    _wrap_comm(kernel, log)
    _wrap_send(kernel, log)
    _wrap_cells(kernel, log)


def read_timings(folder: Path) -> dict[int, list[dict]]:
    """Every kernel's records in ``folder``, by kernel PID, in the order written (a torn last
    line, from a kernel killed while writing it, is left out)."""
    records = {}
    for path in sorted(Path(folder).glob("kernel-*.jsonl")):
        lines = []
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                lines.append(json.loads(line))
            except ValueError:
                continue
        records[int(path.stem.removeprefix("kernel-"))] = lines
    return records


@dataclass(frozen=True)
class ScreenTiming:
    """One click and the screen it led to, in one kernel's records (Unix seconds).

    Attributes:
        step, query: the new screen (``query`` for a question, else None).
        sent: the participant's send of the click (its ``date`` header; None without one).
        handled: the kernel starts handling the click. out: the new screen's state leaves the kernel.
    """

    step: str
    query: int | None
    sent: float | None
    handled: float
    out: float

    @property
    def kernel_s(self) -> float:
        """The kernel's own time: the click handled -> the new screen's message out."""
        return self.out - self.handled

    @property
    def answer(self) -> bool:
        """Whether the click answered a question (its new screen is the next question, or the
        own-preference screen after the last one)."""
        return self.step == "state" or (self.step == "query" and (self.query or 0) >= 2)


@dataclass(frozen=True)
class SessionTiming:
    """One session's timings in its kernel: the visitor's arrival at a pre-started kernel
    (None for a kernel started for them), the first screen's state out, and every click's."""

    session: str
    visitor: float | None
    first: float
    screens: tuple[ScreenTiming, ...]

    @property
    def page_build_s(self) -> float:
        """The visitor's arrival -> the first screen out (NaN for a kernel started for them)."""
        return float("nan") if self.visitor is None else self.first - self.visitor


def sessions_timed(records: dict[int, list[dict]]) -> list[SessionTiming]:
    """The sessions in :func:`read_timings`'s records: each click joined to the next page state
    its kernel sent."""
    found = []
    for lines in records.values():
        session, visitor, first, pending, screens = None, None, float("nan"), None, []
        for line in lines:
            if line["event"] == "visitor":
                visitor = line["t"]
            elif line["event"] == "click" and line.get("event_name") == "click":
                pending = line
            elif line["event"] == "state":
                if session is None:
                    session, first = line["session"], line["t"]
                if pending is not None:
                    screens.append(ScreenTiming(line["step"], line["query"], pending["sent"], pending["t"], line["t"]))
                    pending = None
        if session is not None:
            found.append(SessionTiming(session, visitor, first, tuple(screens)))
    return found
