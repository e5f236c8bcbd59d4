"""The page server's own latency and CPU, apart from any browser: can it hold N participants,
each on their own computer?

    .venv/bin/python benchmarks/bench_server.py [--participants 1,5,20,50] [--conditions idle,hog]
        [--reading 3,8] [--arrivals 0] [--pool 0] [--refill 600] [--server-cpu 1] [--client-cpu 0] [--assets browser]
        [--config configs/default.yaml]

Needs the run's artifacts (stages 01–03 of the config). For each N and condition, a fresh page
server as ``make session`` starts it (:mod:`prefstudy.session.serving`: the episode's storyboards
drawn ahead, one model process, Voilà with a pool of kernels started ahead: ``--pool``, 0 for
N), pinned to the cores ``--server-cpu`` names (one by default); its kernels write their own timings
(:mod:`prefstudy.session.kernel_timing`). N protocol-level participants (tests/voila_client.py:
the page's websocket messages, no browser) in this process, pinned to ``--client-cpu``, arrive
once the pool is ready, at once or evenly over ``--arrivals`` seconds; each fetches the page and the static files a browser fetches
(``--assets browser``: the list one Chromium visit asks for, made first; ``none``: the HTML only),
presses consent and start at once, then answers every question ``--reading`` seconds after it
arrives (``3,8``: drawn uniformly, a person reading two plans), states a preference, finishes.
Condition ``hog``: a busy loop pinned to the server's core while the participants visit.

Prints, per N and condition, the medians and 95th percentiles of: per click, the kernel's own
time (a click's message handled -> the new question's message handed to IOPub), the server's
path (the click sent -> that message leaving the kernel: Voilà's relay and the kernel's queue
too) and the client's round trip; URL -> question 1 with no reading time (the server's time
alone: the HTML, the static files, the websocket, the widgets' state, two clicks), and the
kernel's part of it; the server's CPU seconds per participant during the visits (Voilà, the
kernels, the model process) and each pre-started kernel's CPU before. The sessions it creates
are deleted.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import multiprocessing
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from bench_session import warm_pool  # noqa: E402

from prefstudy.core.artifacts import data_root  # noqa: E402
from prefstudy.core.config import load_config  # noqa: E402
from prefstudy.session.kernel_timing import read_timings, sessions_timed, timing_environment  # noqa: E402
from prefstudy.session.page import write_participant_notebook  # noqa: E402
from prefstudy.session.serving import draw_page_storyboards, page_server  # noqa: E402
from tests.test_browser import CHROMIUM, free_port  # noqa: E402
from tests.voila_client import ProtocolParticipant, run_protocol_participants  # noqa: E402

GOAL_CLICK_P95_S, GOAL_FIRST_QUERY_P95_S = 1.0, 5.0  # at N = 20


def _spin_on(stop, cpu: int) -> None:
    os.sched_setaffinity(0, {cpu})
    while not stop.is_set():
        sum(range(10_000))


@contextlib.contextmanager
def hog_on(cpu: int):
    """A busy loop pinned to core ``cpu`` for the block's duration."""
    context = multiprocessing.get_context("fork")
    stop = context.Event()
    hog = context.Process(target=_spin_on, args=(stop, cpu), daemon=True)
    hog.start()
    try:
        yield
    finally:
        stop.set()
        hog.join(timeout=5)
        if hog.is_alive():
            hog.kill()


def server_processes(pids: tuple[int, ...]) -> dict[int, tuple[str, object]]:
    """The page server's processes by PID, each with its part: ``voila``, ``kernel`` or ``model``."""
    import psutil

    voila, model = (psutil.Process(pid) for pid in pids)
    found = {voila.pid: ("voila", voila), model.pid: ("model", model)}
    for child in voila.children(recursive=True):
        with contextlib.suppress(psutil.Error):
            found[child.pid] = ("kernel" if "ipykernel" in " ".join(child.cmdline()) else "voila", child)
    return found


def cpu_seconds(processes: dict[int, tuple[str, object]]) -> dict[int, float]:
    import psutil

    seconds = {}
    for pid, (_, process) in processes.items():
        with contextlib.suppress(psutil.Error):
            times = process.cpu_times()
            seconds[pid] = times.user + times.system
    return seconds


def browser_assets(notebook: Path, config: str) -> tuple[str, ...]:
    """The same-origin static files one Chromium visit of the page asks for (the page itself,
    its API and its websocket aside), on a server of its own; its session is removed."""
    from playwright.sync_api import sync_playwright

    port, paths = free_port(), []
    with page_server(notebook, port, 0, cwd=ROOT), sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page()
        origin = f"http://127.0.0.1:{port}"
        page.on("request", lambda r: paths.append(r.url.removeprefix(origin)) if r.url.startswith(origin + "/voila/") else None)
        page.goto(f"{origin}/?config={config}", timeout=300_000)
        page.get_by_role("button", name="I agree, start").wait_for(timeout=300_000)
        browser.close()
    return tuple(dict.fromkeys(paths))


def percentiles(values: list[float]) -> tuple[float, float, int]:
    """(median, 95th percentile, n) of the finite values (NaN, NaN, 0 for none)."""
    finite = [v for v in values if np.isfinite(v)]
    return (float(np.median(finite)), float(np.percentile(finite, 95)), len(finite)) if finite else (float("nan"),) * 2 + (0,)


def server_cpus(args) -> set[int]:
    return {int(core) for core in args.server_cpu.split(",")}


def one_round(args, notebook: Path, n: int, condition: str, assets: tuple[str, ...]) -> dict:
    """N participants on a fresh page server, under ``condition``: the figures of :func:`report`."""
    timing = Path(tempfile.mkdtemp(prefix="bench-server-timing-"))
    env = {**os.environ, **timing_environment(timing)}
    pool = args.pool or n
    port = free_port()
    os.sched_setaffinity(0, server_cpus(args))  # Voilà, the model process and every kernel inherit it
    log = open(timing / "voila.log", "wb")  # Voilà's own lines, told when a visit met a problem
    try:
        block = page_server(notebook, port, pool, env=env, cwd=ROOT, refill_s=args.refill, output=log)
        server = block.__enter__()
    finally:
        os.sched_setaffinity(0, {args.client_cpu})
    try:
        warm_pool(server.voila.pid, pool)
        before_procs = server_processes(server.pids())
        prestart = [s for pid, s in cpu_seconds(before_procs).items() if before_procs[pid][0] == "kernel"]
        reading = tuple(float(x) for x in args.reading.split(",")) if "," in args.reading else float(args.reading)
        rng = np.random.default_rng(args.seed + n)
        url = f"http://127.0.0.1:{port}/?config={args.config}"
        participants = [ProtocolParticipant(url, np.random.default_rng(rng.integers(2**32)), reading, assets) for _ in range(n)]
        client_before = time.process_time()
        with hog_on(min(server_cpus(args))) if condition == "hog" else contextlib.nullcontext():
            start_cpu, load = cpu_seconds(server_processes(server.pids())), os.getloadavg()
            visits = asyncio.run(run_protocol_participants(participants, args.arrivals / max(n - 1, 1)))
            procs = server_processes(server.pids())
            end_cpu = cpu_seconds(procs)
        affinity = {part: sorted(p.cpu_affinity()) for _, (part, p) in list(procs.items())[:3]}
    finally:
        block.__exit__(None, None, None)
        log.close()
    used = {part: sum(end_cpu.get(pid, 0.0) - start_cpu.get(pid, 0.0) for pid, (kind, _) in procs.items() if kind == part)
            for part in ("voila", "kernel", "model")}
    records = sessions_timed(read_timings(timing))
    errors = [line for line in (timing / "voila.log").read_text(errors="replace").splitlines()
              if any(word in line for word in ("Error", "Traceback", "[E ", "[W "))]
    shutil.rmtree(timing, ignore_errors=True)
    return {"n": n, "condition": condition, "pool": pool, "arrivals": args.arrivals, "visits": visits, "kernel": records, "cpu": used,
            "client_cpu": time.process_time() - client_before, "prestart": prestart, "load": load, "affinity": affinity,
            "server_errors": errors}


def figures(result: dict) -> dict:
    """The round's medians and 95th percentiles (see the module's docstring) and CPU per participant."""
    visits, n = result["visits"], result["n"]
    answers = [c for timed in result["kernel"] for c in timed.screens if c.answer]
    kernel_q1 = [timed.page_build_s + sum(c.kernel_s for c in timed.screens[:2]) for timed in result["kernel"]]
    cpu = sum(result["cpu"].values())
    return {
        "kernel": percentiles([c.kernel_s for c in answers]),
        "path": percentiles([c.out - c.sent for c in answers if c.sent is not None]),
        "round_trip": percentiles([c.round_trip_s for v in visits for c in v.clicks if c.step == "query"]),
        "first_query": percentiles([v.first_query_s for v in visits]),
        "page": percentiles([v.page_s for v in visits]),
        "kernel_q1": percentiles(kernel_q1),
        "cpu": cpu / n, "cpu_parts": {k: v / n for k, v in result["cpu"].items()},
        "client_cpu": result["client_cpu"] / n, "prestart": float(np.median(result["prestart"])) if result["prestart"] else float("nan"),
        "finished": sum(v.finished for v in visits), "problems": [p for v in visits for p in v.problems],
    }


def report(result: dict, f: dict) -> None:
    """The round's lines."""
    def ms(triple) -> str:
        median, p95, count = triple
        return f"median {median:.3f} s, p95 {p95:.3f} s (n = {count})"

    print(f"N = {result['n']}, {result['condition']} (pool {result['pool']}, arriving over {result['arrivals']:g} s; load average before {result['load'][0]:.2f}; "
          f"affinity {result['affinity']}): {f['finished']} of {result['n']} sessions finished, {len(f['problems'])} problems"
          + "".join(f"\n    {p}" for p in f["problems"][:5])
          + ("".join(f"\n    Voilà: {line[:300]}" for line in result["server_errors"][-8:]) if f["problems"] else ""))
    print(f"  per click: kernel {ms(f['kernel'])}; sent -> out of the kernel {ms(f['path'])}; client round trip {ms(f['round_trip'])}")
    print(f"  URL -> question 1, no reading: {ms(f['first_query'])} (the HTML {ms(f['page'])}); the kernel's part {ms(f['kernel_q1'])}")
    print(f"  server CPU per participant during the visits {f['cpu']:.2f} s (" + ", ".join(f"{k} {v:.2f}" for k, v in f["cpu_parts"].items())
          + f"); each pre-started kernel {f['prestart']:.2f} s before; the clients {f['client_cpu']:.3f} s each", flush=True)


def table(rows: list[tuple[dict, dict]]) -> None:
    print("\n| N | arriving | condition | click, kernel: median / p95 | click, client round trip: median / p95 | URL -> question 1: median / p95 "
          "| server CPU per participant | finished |")
    print("|---|---|---|---|---|---|---|---|")
    for result, f in rows:
        arriving = "at once" if not result["arrivals"] else f"over {result['arrivals']:g} s"
        print(f"| {result['n']} | {arriving} | {result['condition']} | {f['kernel'][0]:.3f} / {f['kernel'][1]:.3f} s | {f['round_trip'][0]:.3f} / "
              f"{f['round_trip'][1]:.3f} s | {f['first_query'][0]:.2f} / {f['first_query'][1]:.2f} s | {f['cpu']:.2f} s "
              f"(+{f['prestart']:.1f} s pre-start) | {f['finished']}/{result['n']} |")
    for result, f in rows:
        if result["n"] == 20:
            met = f["round_trip"][1] <= GOAL_CLICK_P95_S and f["first_query"][1] <= GOAL_FIRST_QUERY_P95_S
            print(f"goal at N = 20, {result['condition']} (p95 click <= {GOAL_CLICK_P95_S:g} s, p95 question 1 <= "
                  f"{GOAL_FIRST_QUERY_P95_S:g} s, server-side): {'met' if met else 'NOT met'}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--participants", default="1,5,20,50")
    parser.add_argument("--conditions", default="idle,hog")
    parser.add_argument("--reading", default="3,8", help="seconds before each answer: a number, or LOW,HIGH for a uniform draw")
    parser.add_argument("--arrivals", type=float, default=0.0, help="seconds over which the participants arrive (0: at once)")
    parser.add_argument("--pool", type=int, default=0, help="kernels Voilà pre-starts; 0: as many as participants")
    parser.add_argument("--refill", type=float, default=600.0, help="seconds before a taken pre-started kernel is replaced")
    parser.add_argument("--server-cpu", default="1", help="the server's cores: one, or a comma list (0,1: both; the hog takes the first)")
    parser.add_argument("--client-cpu", type=int, default=0)
    parser.add_argument("--assets", choices=["browser", "none"], default="browser")
    parser.add_argument("--config", default="configs/default.yaml")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    study = load_config(ROOT / args.config)
    sessions = data_root() / study.name / "sessions"
    before = set(sessions.glob("*.json")) if sessions.is_dir() else set()
    drawn, shown = draw_page_storyboards(ROOT / args.config, episode=0)
    print(f"storyboards drawn ahead: {drawn} of {shown} (0: all in the cache); load average {os.getloadavg()}", flush=True)
    folder = Path(tempfile.mkdtemp())
    notebook = write_participant_notebook(ROOT / "notebooks/09_query_session.ipynb", folder / "09_query_session.ipynb")
    rows = []
    try:
        assets = browser_assets(notebook, args.config) if args.assets == "browser" else ()
        print(f"static files per visit (as Chromium fetched them): {len(assets)}", flush=True)
        for n in (int(x) for x in args.participants.split(",")):
            for condition in args.conditions.split(","):
                result = one_round(args, notebook, n, condition, assets)
                rows.append((result, figures(result)))
                report(*rows[-1])
    finally:
        shutil.rmtree(folder, ignore_errors=True)
        for path in (set(sessions.glob("*.json")) if sessions.is_dir() else set()) - before:
            path.unlink()
    table(rows)


if __name__ == "__main__":
    main()
