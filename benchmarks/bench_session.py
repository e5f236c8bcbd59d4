"""The query page's timings, as participants meet them, in Debian's Chromium (Playwright).

    .venv/bin/python benchmarks/bench_session.py [--participants 1] [--rounds 3] [--config configs/default.yaml] [--pool 0]
        [--refill 1] [--reading 0.3] [--arrivals 0] [--conditions idle,loaded]

Needs the run's artifacts (``make reproduce`` for the default run). Serves notebook 09 on a free
port as ``make session`` does (:mod:`prefstudy.session.serving`: the episode's storyboards drawn
ahead into the study's cache, one model process for every kernel, Voilà with ``--pool``
kernels started ahead); then, twice — idle, and with busy loops on
every core (a machine doing ordinary work) — ``--rounds`` rounds of ``--participants``
scripted participants (tests/participant_driver.py, every screen checked), arriving evenly over
``--arrivals`` seconds (0: all at once), each clicking ``--reading`` seconds after a question
appears (``3,8``: a time drawn uniformly from 3 to 8 s per question, as a person reads two plans). Prints, for each condition, the median and 95th percentile of:
URL -> consent, URL -> question 1 (without reading time), click -> next question; and the
server's memory (Voilà, its kernels and the model process) per participant at the end of a round. The
sessions it creates are deleted. First, in this process: one storyboard drawn as the page draws
it (SVG) against a sharp PNG (160 dpi), the ratio printed.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefstudy.core.artifacts import data_root  # noqa: E402
from prefstudy.core.config import load_config  # noqa: E402
from prefstudy.session.kernel_timing import read_timings, sessions_timed, timing_environment  # noqa: E402
from prefstudy.session.page import write_participant_notebook  # noqa: E402
from prefstudy.session.serving import draw_page_storyboards, page_server  # noqa: E402
from tests.participant_driver import Participant, cpu_hogs, expected_storyboards, run_participants, study_of  # noqa: E402
from tests.test_browser import CHROMIUM, free_port  # noqa: E402


def storyboard_timings(study, repeats: int = 10) -> None:
    """Seconds per storyboard, SVG (the page's) against PNG at 160 dpi, on the same trajectory."""
    import io

    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from prefstudy.core.artifacts import stage_dir
    from prefstudy.evaluation.storyboard import storyboard_figure, storyboard_svg
    from prefstudy.planning.pool import load_pool

    pool = load_pool(stage_dir(study.name, "02_trajectory_pool") / "trajectory_pool.json")
    trajectory = max(pool.trajectories, key=lambda t: len(t.actions))  # the longest plan: the slowest drawing

    def png(fig) -> bytes:
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=160)
        plt.close(fig)
        return buffer.getvalue()

    seconds = {}
    drawers = {"svg": lambda: storyboard_svg([trajectory], ["A"]), "png": lambda: png(storyboard_figure([trajectory], ["A"]))}
    for name, draw in drawers.items():
        draw()  # warm
        started = time.perf_counter()
        for _ in range(repeats):
            draw()
        seconds[name] = (time.perf_counter() - started) / repeats
    print(f"one storyboard ({len(trajectory.actions)} steps): SVG {seconds['svg']:.3f} s, PNG 160 dpi {seconds['png']:.3f} s "
          f"(PNG/SVG {seconds['png'] / seconds['svg']:.2f}x)")


def server_memory_mb(pids: tuple[int, ...]) -> float:
    """Resident memory of processes and all their descendants (Voilà, its kernels, the shared
    model process), in MB."""
    import psutil

    roots = [psutil.Process(pid) for pid in pids]
    return sum(p.memory_info().rss for root in roots for p in [root, *root.children(recursive=True)]) / 2**20


def _cpu_seconds(processes) -> float:
    import psutil

    total = 0.0
    for p in processes:
        try:
            times = p.cpu_times()
            total += times.user + times.system
        except psutil.Error:  # ended meanwhile
            pass
    return total


def warm_pool(pid: int, size: int, timeout_s: float = 600, window_s: float = 2.0) -> None:
    """Wait until the server has ``size`` kernels and it and they have gone quiet: less than 5% of
    one core used, all together, over ``window_s`` (each kernel has run the page's imports and
    material and waits for its visitor)."""
    import psutil

    deadline = time.time() + timeout_s
    server = psutil.Process(pid)
    while time.time() < deadline:
        processes = [server, *server.children(recursive=True)]
        kernels = [p for p in processes if "ipykernel" in " ".join(_command(p))]
        before = _cpu_seconds(processes)
        time.sleep(window_s)
        if len(kernels) >= size and _cpu_seconds(processes) - before < 0.05 * window_s:
            print(f"pool of {len(kernels)} pre-started kernels ready", flush=True)
            return
    print(f"the pool of {size} kernels was not ready within {timeout_s:.0f} s", flush=True)


def _command(process) -> list[str]:
    import psutil

    try:
        return process.cmdline()
    except psutil.Error:  # a kernel that ended meanwhile (a zombie until reaped)
        return []


def _is_browser(process) -> bool:
    """Chromium (browser, renderers, helpers) or Playwright's driver."""
    import psutil

    try:
        return any(word in process.name() for word in ("chrom", "node")) or "playwright" in " ".join(process.cmdline()[:2])
    except psutil.Error:
        return False


class CpuAccount:
    """CPU seconds used during a round, by who used them: the page server (Voilà, its kernels, the
    model process) and the participants' browsers (Chromium and Playwright's driver, children of
    this process), sampled every ``period_s`` (a process that ends keeps its last sample)."""

    def __init__(self, server_pids: tuple[int, ...], period_s: float = 1.0) -> None:
        import threading

        self._roots, self._period = server_pids, period_s
        self._seen: dict[int, tuple[str, float]] = {}
        self.timeline: list[tuple[float, dict[str, float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _sample(self) -> None:
        import psutil

        server = [p for pid in self._roots for root in [psutil.Process(pid)] for p in [root, *root.children(recursive=True)]]
        browsers = [p for p in psutil.Process().children(recursive=True) if _is_browser(p)]  # not the busy loops
        for group, processes in (("server", server), ("browsers", browsers)):
            for p in processes:
                try:
                    times = p.cpu_times()
                except psutil.Error:
                    continue
                self._seen[p.pid] = (group, times.user + times.system)
        totals: dict[str, float] = {}
        for group, seconds in self._seen.values():
            totals[group] = totals.get(group, 0.0) + seconds
        self.timeline.append((time.perf_counter(), totals))

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self._sample()

    def __enter__(self) -> "CpuAccount":
        self._sample()
        self._thread.start()
        return self

    def __exit__(self, *_) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()

    def used(self) -> dict[str, float]:
        """CPU seconds per group over the round."""
        (_, first), (_, last) = self.timeline[0], self.timeline[-1]
        return {group: last.get(group, 0.0) - first.get(group, 0.0) for group in last}

    def busiest(self, window_s: float = 10.0) -> dict[str, float]:
        """Cores used per group in the window of ``window_s`` in which all together used the most."""
        best: dict[str, float] = {}
        for k, (start, before) in enumerate(self.timeline):
            end = next(((t, after) for t, after in self.timeline[k:] if t - start >= window_s), None)
            if end is None:
                break
            cores = {g: (end[1].get(g, 0.0) - before.get(g, 0.0)) / (end[0] - start) for g in end[1]}
            if sum(cores.values()) > sum(best.values()):
                best = cores
        return best


def summary(name: str, values: list[float]) -> str:
    """Median and 95th percentile of the values measured (a visit that never got there has NaN: counted apart)."""
    measured = [v for v in values if np.isfinite(v)]
    missing = f"; {len(values) - len(measured)} never got there" if len(measured) < len(values) else ""
    if not measured:
        return f"{name}: none measured (n = {len(values)}{missing})"
    return (f"{name}: median {np.median(measured):.2f} s, 95th percentile {np.percentile(measured, 95):.2f} s "
            f"(n = {len(measured)}{missing})")


def server_side(timing: Path, sessions: set[str]) -> str:
    """The server's side of the visits of ``sessions``, from the page kernels' own timings: each
    answer's click handled -> the next question's message out of the kernel, and a pre-started
    kernel's visitor -> the consent screen out."""
    timed = [t for t in sessions_timed(read_timings(timing)) if t.session in sessions]
    clicks = [s.kernel_s for t in timed for s in t.screens if s.answer]
    return (summary("server side (the kernel's own): click -> next question out", clicks) + "; "
            + summary("visitor -> consent screen out", [t.page_build_s for t in timed]))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--participants", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--config", default="configs/default.yaml")
    parser.add_argument("--conditions", default="idle,loaded")
    parser.add_argument("--pool", type=int, default=0,
                        help="kernels Voilà pre-starts (--preheat_kernel --pool_size, as make session does); 0: none")
    parser.add_argument("--refill", type=float, default=1.0,
                        help="seconds after a visitor takes a pre-started kernel before its replacement starts (make session's SESSION_REFILL_S)")
    parser.add_argument("--reading", default="0.3", help="seconds before each click: a number, or LOW,HIGH for a uniform draw")
    parser.add_argument("--arrivals", type=float, default=0.0, help="seconds over which the participants arrive (0: at once)")
    args = parser.parse_args()
    reading = tuple(float(x) for x in args.reading.split(",")) if "," in args.reading else float(args.reading)
    stagger = args.arrivals / max(args.participants - 1, 1)

    study = load_config(ROOT / args.config)
    storyboard_timings(study)
    data = data_root() / study.name
    sessions = data / "sessions"
    before = set(sessions.glob("*.json")) if sessions.is_dir() else set()
    started = time.perf_counter()
    drawn, shown = draw_page_storyboards(ROOT / args.config, episode=0)
    print(f"storyboards drawn ahead (sessions serve does it): {drawn} of {shown} queries in {time.perf_counter() - started:.1f} s "
          "on every core (0: read from the cache)", flush=True)
    folder = Path(tempfile.mkdtemp())
    served = write_participant_notebook(ROOT / "notebooks/09_query_session.ipynb", folder / "09_query_session.ipynb")
    port = free_port()
    timing = folder / "kernel-timing"  # the kernels' own timings: the server's side of each click, apart from the browser's
    server_block = page_server(served, port, args.pool, env={**os.environ, **timing_environment(timing)}, cwd=ROOT,
                               refill_s=args.refill)
    server = server_block.__enter__()  # left in the finally below
    url = f"http://127.0.0.1:{port}/?config={args.config}"
    material = study_of(data, study)
    expected = expected_storyboards(material[2])
    rng = np.random.default_rng(0)
    try:
        for condition in args.conditions.split(","):
            visits, memory, cpu, peak = [], [], [], []
            for _ in range(args.rounds):
                if args.pool > 0:
                    warm_pool(server.voila.pid, args.pool)  # the pool refills after each round
                participants = [Participant(material, int(rng.integers(material[3].size)), expected, gap_s=reading,
                                            rng=np.random.default_rng(rng.integers(2**32))) for _ in range(args.participants)]
                started = time.perf_counter()
                with contextlib.ExitStack() as stack:
                    if condition == "loaded":
                        stack.enter_context(cpu_hogs())
                    account = stack.enter_context(CpuAccount(server.pids()))
                    round_visits = run_participants(url, participants, CHROMIUM, stagger_s=stagger)
                    memory.append(server_memory_mb(server.pids()) / args.participants)
                used = account.used()
                cpu.append({group: seconds / args.participants for group, seconds in used.items()})
                peak.append(account.busiest())
                visits += round_visits
                print(f"  {condition}: a round of {args.participants} in {time.perf_counter() - started:.1f} s", flush=True)
            problems = [p for v in visits for p in v.problems]
            arriving = "at once" if not args.arrivals else f"arriving over {args.arrivals:g} s"
            print(f"{condition} ({os.cpu_count()} cores{', every one busy' if condition == 'loaded' else ''}), "
                  f"{args.participants} participant(s) {arriving}, reading {args.reading} s, pool {args.pool}, {args.rounds} round(s), refill after {args.refill:g} s:")
            print("  " + summary("URL -> consent", [v.to_consent_s for v in visits]))
            print("  " + summary("URL -> question 1", [v.to_first_query_s for v in visits]) + "  (target: 5 s)")
            print("  " + summary("click -> next question", [c for v in visits for c in v.clicks_s]) + "  (target: 1 s)")
            print("  " + server_side(timing, {v.session for v in visits}))
            print("  CPU seconds per participant: " + ", ".join(f"{g} {np.median([c.get(g, 0.0) for c in cpu]):.1f}" for g in ("server", "browsers"))
                  + "; the busiest 10 s: " + ", ".join(f"{g} {np.median([c.get(g, 0.0) for c in peak]):.2f}" for g in ("server", "browsers"))
                  + f" of {os.cpu_count()} cores")
            print(f"  server memory per participant: {np.median(memory):.0f} MB; problems seen: {len(problems)}"
                  + "".join(f"\n    {p}" for p in problems[:5]))
    finally:
        server_block.__exit__(None, None, None)
        shutil.rmtree(folder, ignore_errors=True)
        for path in set(sessions.glob("*.json")) - before:
            path.unlink()


if __name__ == "__main__":
    main()
