"""Participants of the query page that cost the machine almost nothing: no browser, the page's
protocol itself. Each one loads the page (the HTML, and the static files a browser fetches),
connects to its kernel's websocket as Voilà's front end does (Jupyter messages, the legacy
framing browsers use), fetches the widgets' state through ipywidgets' control comm, and presses the
page's buttons by sending the comm message a click sends (``{"method": "custom", "content":
{"event": "click"}}``), reading each new screen from the page's hidden state (the
``page-state`` span every screen writes last). It completes a whole session: consent, every
question, its own preference, the reveal, Finish; then closes its websocket.

Used by ``benchmarks/bench_server.py`` (the page server's own latency) and its test, which
checks that the answers really reach the session file.
"""

from __future__ import annotations

import asyncio
import json
import re
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from urllib.parse import urlsplit

import numpy as np

NEXT_SCREEN_S = 60.0  # a screen that does not follow a click within this long is a hang
PAGE_S = 600.0  # the page's HTML, on a machine starting many kernels
PARALLEL_ASSETS = 6  # the connections a browser opens to one host
STATE = re.compile(r"class='page-state'[^>]*?data-step='(\w+)'")
BUTTONS = {"agree": "I agree, start", "start": "Start the questions", "left": "I prefer A", "right": "I prefer B",
           "none": "No preference", "save": "Save my answers", "finish": "Finish"}
SUBPROTOCOL = "v1.kernel.websocket.jupyter.org"  # the framing Voilà's front end speaks
CONTROL_PROTOCOL = "1.0.0"  # ipywidgets 8's control comm refuses a front end that does not name its version
VERDICT = ("Yes", "Partly", "No")  # the reveal's optional question, told apart from the own-preference questions


@dataclass
class Click:
    """One press of a button: the screen it was pressed on, when it was sent and when the next
    screen's state arrived (Unix seconds, this machine's clock); the round trip in seconds."""

    step: str
    query: int | None
    sent: float
    received: float
    pressed: str = ""  # the button's label
    shown: tuple[str | None, str | None] = (None, None)  # a question's (left, right) trajectories, as its state says

    @property
    def round_trip_s(self) -> float:
        return self.received - self.sent


@dataclass
class ProtocolVisit:
    """What one protocol participant met (Unix seconds; NaN where it never got there)."""

    session: str = ""
    kernel: str = ""
    started: float = float("nan")
    page_s: float = float("nan")  # URL -> the page's HTML, whole
    assets_s: float = float("nan")  # URL -> the HTML and every static file
    consent_s: float = float("nan")  # URL -> the consent screen's state (websocket open, widgets' state read)
    first_query_s: float = float("nan")  # URL -> question 1's state, consent and start pressed at once
    clicks: list[Click] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    finished: bool = False


def encode_frame(channel: str, parts: list[dict]) -> bytes:
    """A Jupyter message for the websocket in the framing browsers use
    (``v1.kernel.websocket.jupyter.org``): the count of offsets, the offsets (8 bytes each,
    little-endian), the channel's name, then header, parent header, metadata and content as JSON."""
    blobs = [json.dumps(part).encode("utf-8") for part in parts]
    offsets = [8 * (1 + 1 + len(blobs) + 1)]
    for blob in [channel.encode("utf-8"), *blobs]:
        offsets.append(offsets[-1] + len(blob))
    return b"".join([len(offsets).to_bytes(8, "little"), *(o.to_bytes(8, "little") for o in offsets),
                     channel.encode("utf-8"), *blobs])


def decode_frame(frame: bytes) -> dict:
    """A Jupyter message from the websocket (:func:`encode_frame`'s framing): ``channel``,
    ``header``, ``content``; its buffers (the storyboards' bytes) are not needed to follow the page."""
    count = int.from_bytes(frame[:8], "little")
    offsets = [int.from_bytes(frame[8 * (i + 1):8 * (i + 2)], "little") for i in range(count)]
    parts = [frame[offsets[i]:offsets[i + 1]] for i in range(count - 1)]
    return {"channel": parts[0].decode("utf-8"), "header": json.loads(parts[1]), "content": json.loads(parts[4])}


def page_state(value: str) -> dict | None:
    """``{"step", "query", "left", "right", "session"}`` of the page's hidden state, else None."""
    found = STATE.search(value or "")
    if found is None:
        return None
    attributes = dict(re.findall(r"data-(\w+)='([^']*)'", value))
    query = attributes.get("query")
    return {"step": found.group(1), "query": int(query) if query else None, "session": attributes.get("session", ""),
            "left": attributes.get("left"), "right": attributes.get("right")}


class PageConnection:
    """One page's websocket to its kernel: sends shell messages, follows the widgets' state."""

    def __init__(self, socket, session_id: str) -> None:
        self.socket, self.session_id = socket, session_id
        self.states: dict[str, dict] = {}  # model id -> its state, as updated
        self.state: dict | None = None  # the page's hidden state, latest
        self.state_at = float("nan")
        self.changed = asyncio.Event()
        self.reader = asyncio.get_running_loop().create_task(self._read())

    def send(self, msg_type: str, content: dict, metadata: dict | None = None) -> float:
        """Send a shell message; returns when (Unix seconds)."""
        header = {"msg_id": uuid.uuid4().hex, "msg_type": msg_type, "session": self.session_id, "username": "",
                  "version": "5.3", "date": datetime.now(timezone.utc).isoformat(timespec="microseconds").replace("+00:00", "Z")}
        sent = time.time()
        self.socket.write_message(encode_frame("shell", [header, {}, metadata or {}, content]), binary=True)
        return sent

    def click(self, model: str) -> float:
        return self.send("comm_msg", {"comm_id": model, "data": {"method": "custom", "content": {"event": "click"}}})

    def choose(self, model: str, index: int) -> float:
        return self.send("comm_msg", {"comm_id": model, "data": {"method": "update", "state": {"index": index}, "buffer_paths": []}})

    async def _read(self) -> None:
        while True:
            frame = await self.socket.read_message()
            if frame is None:
                return
            message = decode_frame(frame)
            if message["channel"] == "iopub" and message["header"].get("msg_type") == "comm_msg":
                self._update(message["content"].get("comm_id"), message["content"].get("data", {}))

    def _update(self, model: str, data: dict) -> None:
        if data.get("method") == "update_states":  # the control comm's answer: every widget at once
            for key, described in data.get("states", {}).items():
                self.states[key] = dict(described.get("state", {}))
                self._note(described.get("state", {}))
        elif data.get("method") == "update":
            self.states.setdefault(model, {}).update(data.get("state", {}))
            self._note(data.get("state", {}))

    def _note(self, state: dict) -> None:
        found = page_state(state.get("value")) if isinstance(state.get("value"), str) else None
        if found is not None:
            self.state, self.state_at = found, time.time()
            self.changed.set()

    async def screen(self, done, timeout_s: float = NEXT_SCREEN_S) -> bool:
        """Wait until ``done(state)``; False when it does not come within ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while self.state is None or not done(self.state):
            self.changed.clear()
            left = deadline - time.monotonic()
            if left <= 0 or self.reader.done():
                return False
            try:
                await asyncio.wait_for(self.changed.wait(), left)
            except asyncio.TimeoutError:
                return False
        return True

    def button(self, label: str) -> str:
        return next(k for k, s in self.states.items() if s.get("_model_name") == "ButtonModel" and s.get("description") == label)

    def own_preference_questions(self) -> list[tuple[str, int]]:
        """(model id, option count) of the own-preference questions (every radio but the reveal's)."""
        return [(k, len(s.get("_options_labels", ()))) for k, s in self.states.items()
                if s.get("_model_name") == "RadioButtonsModel" and tuple(s.get("_options_labels", ())) != VERDICT]


class ProtocolParticipant:
    """A participant answering at random, ``reading`` seconds after each question arrives (a
    number, or (low, high) for a uniform draw per question from ``rng``); consent and "Start
    the questions" are pressed at once, so that URL -> question 1 is the server's time alone.

    Args:
        url: the page's URL (its query string included). assets: the static files' paths to
            fetch after the HTML, as a browser does on a first visit (none: ``()``).
    """

    def __init__(self, url: str, rng: np.random.Generator, reading: float | tuple[float, float] = 0.3,
                 assets: tuple[str, ...] = ()) -> None:
        self.url, self.rng, self.reading, self.assets = url, rng, reading, assets
        self.visit = ProtocolVisit()

    def _gap(self) -> float:
        return float(self.rng.uniform(*self.reading)) if isinstance(self.reading, tuple) else float(self.reading)

    async def run(self) -> ProtocolVisit:
        """The whole visit; every problem is recorded in the visit, never raised."""
        visit = self.visit
        visit.started = time.time()
        try:
            page = await self._load()
            if page is not None:
                await self._session(page)
        except Exception as error:  # noqa: BLE001 - a participant's failure is a measurement, not a crash of the others
            visit.problems.append(f"{type(error).__name__}: {error}")
        return visit

    async def _load(self) -> PageConnection | None:
        from tornado.httpclient import AsyncHTTPClient, HTTPRequest
        from tornado.websocket import websocket_connect

        client = AsyncHTTPClient()
        reply = await client.fetch(HTTPRequest(self.url, request_timeout=PAGE_S, connect_timeout=PAGE_S))
        self.visit.page_s = time.time() - self.visit.started
        body = reply.body.decode("utf-8", "replace")
        found = re.search(r'"kernelId": "([0-9a-f-]+)"', body)
        if found is None:
            said = " ".join(re.sub(r"<[^>]+>", " ", re.sub(r"(?s)<(script|style).*?</\1>", " ", body)).split())
            self.visit.problems.append(f"the page names no kernel (HTTP {reply.code}, {len(body)} characters: {said[:300]!r})")
            return None
        self.visit.kernel = found.group(1)
        await self._assets(client)
        self.visit.assets_s = time.time() - self.visit.started
        base = urlsplit(self.url)
        socket = await websocket_connect(HTTPRequest(f"ws://{base.netloc}/api/kernels/{self.visit.kernel}/channels?session_id="
                                                     f"{uuid.uuid4()}", connect_timeout=PAGE_S),
                                         max_message_size=64 * 2**20, subprotocols=[SUBPROTOCOL])
        page = PageConnection(socket, uuid.uuid4().hex)
        page.send("kernel_info_request", {})
        control = uuid.uuid4().hex
        page.send("comm_open", {"comm_id": control, "target_name": "jupyter.widget.control", "data": {}},
                  {"version": CONTROL_PROTOCOL})
        page.send("comm_msg", {"comm_id": control, "data": {"method": "request_states"}})
        return page

    async def _assets(self, client) -> None:
        from tornado.httpclient import HTTPRequest

        base = urlsplit(self.url)
        limit = asyncio.Semaphore(PARALLEL_ASSETS)

        async def one(path: str) -> None:
            async with limit:
                await client.fetch(HTTPRequest(f"{base.scheme}://{base.netloc}{path}", request_timeout=PAGE_S), raise_error=False)

        await asyncio.gather(*(one(path) for path in self.assets))

    async def _press(self, page: PageConnection, label: str, done) -> bool:
        """Press a button; record the round trip to the screen ``done`` tells."""
        before = page.state or {}
        sent = page.click(page.button(label))
        if not await page.screen(done):
            self.visit.problems.append(f"no screen followed {label!r} on {before.get('step')} {before.get('query') or ''} "
                                       f"within {NEXT_SCREEN_S:.0f} s")
            return False
        self.visit.clicks.append(Click(before.get("step", ""), before.get("query"), sent, page.state_at, label,
                                       (before.get("left"), before.get("right"))))
        return True

    async def _session(self, page: PageConnection) -> None:
        visit = self.visit
        if not await page.screen(lambda s: s["step"] == "consent", PAGE_S):
            visit.problems.append(f"no consent screen (the page is at {page.state})")
            return
        visit.consent_s, visit.session = page.state_at - visit.started, page.state["session"]
        if not (await self._press(page, BUTTONS["agree"], lambda s: s["step"] == "instructions")
                and await self._press(page, BUTTONS["start"], lambda s: s["step"] == "query")):
            return
        visit.first_query_s = page.state_at - visit.started
        while page.state["step"] == "query":
            number = page.state["query"]
            await asyncio.sleep(self._gap())
            side = ("left", "right", "none")[int(self.rng.integers(3))]
            if not await self._press(page, BUTTONS[side], lambda s, n=number: s["step"] != "query" or s["query"] == n + 1):
                return
        for model, options in page.own_preference_questions():
            page.choose(model, int(self.rng.integers(options)))
        if not (await self._press(page, BUTTONS["save"], lambda s: s["step"] == "reveal")
                and await self._press(page, BUTTONS["finish"], lambda s: s["step"] == "finished")):
            return
        visit.finished = True
        page.socket.close()  # the kernel stays until Voilà culls it, as after a tab is closed


async def run_protocol_participants(participants: list[ProtocolParticipant], stagger_s: float = 0.0) -> list[ProtocolVisit]:
    """Every participant's visit at once (the k-th starting ``k * stagger_s`` later), in this
    process's event loop."""
    from tornado.httpclient import AsyncHTTPClient

    AsyncHTTPClient.configure(None, max_clients=max(10, PARALLEL_ASSETS * len(participants)))

    async def one(k: int, participant: ProtocolParticipant) -> ProtocolVisit:
        await asyncio.sleep(k * stagger_s)
        return await participant.run()

    return list(await asyncio.gather(*(one(k, p) for k, p in enumerate(participants))))
