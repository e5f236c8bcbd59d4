"""The query page's timings, as participants meet them, in Debian's Chromium (Playwright).

    .venv/bin/python benchmarks/bench_session.py [--participants 1] [--rounds 3] [--config configs/default.yaml] [--pool 0]
        [--reading 0.3] [--arrivals 0]

Needs the run's artifacts (``make reproduce`` for the default run). Serves notebook 09 with
Voilà on a free port (as ``make session`` does); then, twice — idle, and with busy loops on
every core (a machine doing ordinary work) — ``--rounds`` rounds of ``--participants``
scripted participants (tests/participant_driver.py, every screen checked), arriving evenly over
``--arrivals`` seconds (0: all at once), each clicking ``--reading`` seconds after a question
appears (``3,8``: a time drawn uniformly from 3 to 8 s per question, as a person reads two plans). Prints, for each condition, the median and 95th percentile of:
URL -> consent, URL -> question 1 (without reading time), click -> next question; and the
server's memory (its kernels and their children) per participant at the end of a round. The
sessions it creates are deleted. First, in this process: one storyboard drawn as the page draws
it (SVG) against a sharp PNG (160 dpi), the ratio printed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefstudy.core.artifacts import data_root  # noqa: E402
from prefstudy.core.config import load_config  # noqa: E402
from prefstudy.session.page import write_participant_notebook  # noqa: E402
from tests.participant_driver import Participant, cpu_hogs, expected_storyboards, run_participants, study_of  # noqa: E402
from tests.test_browser import CHROMIUM, free_port, wait_until_serving  # noqa: E402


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


def server_memory_mb(pid: int) -> float:
    """Resident memory of a process and all its descendants (the server, its kernels, their
    model processes), in MB."""
    import psutil

    root = psutil.Process(pid)
    return sum(p.memory_info().rss for p in [root, *root.children(recursive=True)]) / 2**20


def warm_pool(pid: int, size: int, timeout_s: float = 300) -> None:
    """Wait until the server has ``size`` kernels and they have gone quiet (each has run the
    page's imports and waits for its visitor)."""
    import psutil

    deadline = time.time() + timeout_s
    while time.time() < deadline:
        kernels = []
        for p in psutil.Process(pid).children(recursive=True):
            try:
                if "ipykernel" in " ".join(p.cmdline()):
                    kernels.append(p)
            except psutil.Error:  # a kernel that ended meanwhile (a zombie until reaped)
                pass
        try:
            busy = sum(p.cpu_percent(interval=0.5) for p in kernels)
        except psutil.Error:
            continue
        if len(kernels) >= size and busy < 10 * size:
            print(f"pool of {len(kernels)} pre-started kernels ready", flush=True)
            return
        time.sleep(1)
    print(f"the pool of {size} kernels was not ready within {timeout_s:.0f} s", flush=True)


def summary(name: str, values: list[float]) -> str:
    """Median and 95th percentile of the values measured (a visit that never got there has NaN: counted apart)."""
    measured = [v for v in values if np.isfinite(v)]
    missing = f"; {len(values) - len(measured)} never got there" if len(measured) < len(values) else ""
    if not measured:
        return f"{name}: none measured (n = {len(values)}{missing})"
    return (f"{name}: median {np.median(measured):.2f} s, 95th percentile {np.percentile(measured, 95):.2f} s "
            f"(n = {len(measured)}{missing})")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--participants", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--config", default="configs/default.yaml")
    parser.add_argument("--conditions", default="idle,loaded")
    parser.add_argument("--pool", type=int, default=0,
                        help="kernels Voilà pre-starts (--preheat_kernel --pool_size, as make session does); 0: none")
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
    folder = Path(tempfile.mkdtemp())
    served = write_participant_notebook(ROOT / "notebooks/09_query_session.ipynb", folder / "09_query_session.ipynb")
    port = free_port()
    preheat = ["--preheat_kernel=True", f"--pool_size={args.pool}"] if args.pool > 0 else []
    server = subprocess.Popen([str(ROOT / ".venv/bin/voila"), str(served), "--no-browser", f"--port={port}", "--Voila.ip=127.0.0.1",
                               *preheat], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env={**os.environ, "MPLBACKEND": "agg"})
    wait_until_serving(f"http://127.0.0.1:{port}")
    url = f"http://127.0.0.1:{port}/?config={args.config}"
    material = study_of(data, study)
    expected = expected_storyboards(material[2])
    rng = np.random.default_rng(0)
    try:
        for condition in args.conditions.split(","):
            visits, memory = [], []
            for _ in range(args.rounds):
                if args.pool > 0:
                    warm_pool(server.pid, args.pool)  # the pool refills after each round
                participants = [Participant(material, int(rng.integers(material[3].size)), expected, gap_s=reading,
                                            rng=np.random.default_rng(rng.integers(2**32))) for _ in range(args.participants)]
                started = time.perf_counter()
                if condition == "loaded":
                    with cpu_hogs():
                        round_visits = run_participants(url, participants, CHROMIUM, stagger_s=stagger)
                else:
                    round_visits = run_participants(url, participants, CHROMIUM, stagger_s=stagger)
                memory.append(server_memory_mb(server.pid) / args.participants)
                visits += round_visits
                print(f"  {condition}: a round of {args.participants} in {time.perf_counter() - started:.1f} s", flush=True)
            problems = [p for v in visits for p in v.problems]
            arriving = "at once" if not args.arrivals else f"arriving over {args.arrivals:g} s"
            print(f"{condition} ({os.cpu_count()} cores{', every one busy' if condition == 'loaded' else ''}), "
                  f"{args.participants} participant(s) {arriving}, reading {args.reading} s, pool {args.pool}, {args.rounds} round(s):")
            print("  " + summary("URL -> consent", [v.to_consent_s for v in visits]))
            print("  " + summary("URL -> question 1", [v.to_first_query_s for v in visits]) + "  (target: 5 s)")
            print("  " + summary("click -> next question", [c for v in visits for c in v.clicks_s]) + "  (target: 1 s)")
            print(f"  server memory per participant: {np.median(memory):.0f} MB; problems seen: {len(problems)}"
                  + "".join(f"\n    {p}" for p in problems[:5]))
    finally:
        server.terminate()
        server.wait(timeout=30)
        shutil.rmtree(folder, ignore_errors=True)
        for path in set(sessions.glob("*.json")) - before:
            path.unlink()


if __name__ == "__main__":
    main()
