"""The query page's timings, as a participant meets them, in Debian's Chromium (Playwright).

    .venv/bin/python benchmarks/bench_session.py [--visits 10] [--config configs/default.yaml]

Needs the default run's artifacts (``make reproduce``). Serves notebook 09 with Voilà on a
free port (as ``make session`` does), then, per visit: the seconds from opening the URL to the
first screen (consent), from "I agree" through the instructions to the first query, and from
each answer's click to the next query's storyboards. Prints medians and the issue's targets
(first query within 5 s, next query within 1 s); the sessions it creates are deleted. First,
in this process: one storyboard drawn as the page draws it (SVG) against a sharp PNG (160 dpi,
what the page drew before), the ratio printed.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from prefstudy.core.artifacts import data_root  # noqa: E402
from prefstudy.core.config import load_config  # noqa: E402
from prefstudy.session.page import write_participant_notebook  # noqa: E402
from tests.test_browser import CHROMIUM, free_port, wait_until_serving  # noqa: E402


def storyboard_timings(study, repeats: int = 10) -> None:
    """Seconds per storyboard, SVG (the page's) against PNG at 160 dpi, on the same trajectory."""
    import io

    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from prefstudy.core.artifacts import stage_dir
    from prefstudy.evaluation.storyboard import storyboard_figure
    from prefstudy.planning.pool import load_pool
    from prefstudy.session.page import _svg

    pool = load_pool(stage_dir(study.name, "02_trajectory_pool") / "trajectory_pool.json")
    trajectory = max(pool.trajectories, key=lambda t: len(t.actions))  # the longest plan: the slowest drawing

    def png(fig) -> bytes:
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=160)
        plt.close(fig)
        return buffer.getvalue()

    seconds = {}
    for name, write in (("svg", _svg), ("png", png)):
        write(storyboard_figure([trajectory], ["A"]))  # warm
        started = time.perf_counter()
        for _ in range(repeats):
            write(storyboard_figure([trajectory], ["A"]))
        seconds[name] = (time.perf_counter() - started) / repeats
    print(f"one storyboard ({len(trajectory.actions)} steps): SVG {seconds['svg']:.3f} s, PNG 160 dpi {seconds['png']:.3f} s "
          f"(PNG/SVG {seconds['png'] / seconds['svg']:.2f}x)")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--visits", type=int, default=10)  # medians of at least 10
    parser.add_argument("--config", default="configs/default.yaml")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    study = load_config(ROOT / args.config)
    storyboard_timings(study)
    sessions = data_root() / study.name / "sessions"
    before = set(sessions.glob("*.json")) if sessions.is_dir() else set()
    folder = Path(tempfile.mkdtemp())
    served = write_participant_notebook(ROOT / "notebooks/09_query_session.ipynb", folder / "09_query_session.ipynb")
    port = free_port()
    server = subprocess.Popen([str(ROOT / ".venv/bin/voila"), str(served), "--no-browser", f"--port={port}", "--Voila.ip=127.0.0.1"],
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env={"MPLBACKEND": "agg", **dict(__import__("os").environ)})
    url = f"http://127.0.0.1:{port}/?config={args.config}"
    wait_until_serving(f"http://127.0.0.1:{port}")
    first_screen, first_query, next_query = [], [], []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
            for _ in range(args.visits):
                page = browser.new_page(viewport={"width": 1366, "height": 768})
                started = time.perf_counter()
                page.goto(url, timeout=300_000)
                page.wait_for_selector("span.page-state[data-step='consent']", state="attached", timeout=300_000)
                first_screen.append(time.perf_counter() - started)
                started = time.perf_counter()
                page.get_by_role("button", name="I agree, start").click()
                page.get_by_role("button", name="Start the questions").click()
                page.wait_for_selector("span.page-state[data-step='query'][data-query='1']", state="attached", timeout=120_000)
                first_query.append(time.perf_counter() - started)
                for number in range(1, 10):
                    time.sleep(0.8)  # the page ignores clicks in a query's first 0.6 s (a double click's second)
                    started = time.perf_counter()
                    page.get_by_role("button", name="I prefer A", exact=True).click()
                    page.wait_for_selector(f"span.page-state[data-query='{number + 1}']", state="attached", timeout=120_000)
                    next_query.append(time.perf_counter() - started)
                page.close()
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
        shutil.rmtree(folder, ignore_errors=True)
        for path in set(sessions.glob("*.json")) - before:
            path.unlink()
    print(f"visits: {args.visits}, clicks timed: {len(next_query)}")
    print(f"open the URL -> first screen (consent):  median {statistics.median(first_screen):.2f} s  "
          f"(all: {', '.join(f'{t:.1f}' for t in first_screen)})")
    print(f"'I agree' -> first query (through the instructions):  median {statistics.median(first_query):.2f} s")
    print(f"click -> next query:  median {statistics.median(next_query):.2f} s, max {max(next_query):.2f} s  (target: 1 s)")
    total = statistics.median(first_screen) + statistics.median(first_query)
    print(f"open the URL -> first query, without the participant's reading time: {total:.2f} s  (target: 5 s)")


if __name__ == "__main__":
    main()
