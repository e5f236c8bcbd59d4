"""The query page's drawings: the SVG of a query is a pure function of the query, whatever else
draws at the same time, and the page's process never imports pyplot or torch."""

import io
import subprocess
import sys
import threading

import numpy as np

from prefstudy.planning.pool import load_pool
from tests.conftest import ROOT


def _pool(smoke_chain):
    tmp, _ = smoke_chain
    return load_pool(tmp / "data/smoke/02_trajectory_pool/trajectory_pool.json")


def test_a_querys_svg_is_the_same_bytes_whatever_else_is_drawing(smoke_chain):
    """The instructions' example and query 1 drawn concurrently, many times, on the page's
    drawing threads of three pages at once and beside a pyplot figure drawn on another
    thread: every SVG equals the one drawn alone."""
    import matplotlib

    matplotlib.use("agg")
    import matplotlib.pyplot as plt

    from prefstudy.session.drawings import Drawings, storyboards_svg

    pool = _pool(smoke_chain)
    example, query = (0, 1), (2, 3)
    alone = {example: storyboards_svg(pool, example, ("Example A", "Example B")), query: storyboards_svg(pool, query, ("A", "B"))}
    assert alone[example] != alone[query] and all(b"viewBox" in svg for svg in alone[query])
    results, errors = [], []

    def page(k: int) -> None:
        try:
            drawings = Drawings(pool)
            for _ in range(4):
                drawings.prepare(example, ("Example A", "Example B"))
                drawings.prepare(query, ("A", "B"))
                results.append((example, drawings.storyboards(example, ("Example A", "Example B"))))
                results.append((query, drawings.storyboards(query, ("A", "B"))))
        except Exception as error:  # noqa: BLE001 - reported by the assertion below
            errors.append(error)

    def notebook() -> None:
        for _ in range(6):
            fig, ax = plt.subplots(figsize=(9, 3), dpi=72)  # another figure size and dpi, through pyplot
            ax.plot(range(10))
            fig.savefig(io.BytesIO(), format="svg")
            plt.close(fig)

    threads = [threading.Thread(target=page, args=(k,)) for k in range(3)] + [threading.Thread(target=notebook)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=300)
    assert not errors and len(results) == 24
    assert all(svgs == alone[ids] for ids, svgs in results)


def test_the_pages_process_never_imports_pyplot_or_torch(smoke_chain):
    """A page built and clicked through its first query, as notebook 09 builds it, in a fresh
    process: matplotlib is used (the storyboards), pyplot and torch never are."""
    tmp, _ = smoke_chain
    script = f"""
import os, sys
os.environ["PREFSTUDY_DATA"] = {str(tmp / "data")!r}
import numpy as np
from prefstudy.core.artifacts import data_root, load_npz, stage_dir
from prefstudy.core.config import load_config
from prefstudy.data.dataset import load_choice_model
from prefstudy.evaluation.active import test_query_pool
from prefstudy.planning.pool import load_pool
from prefstudy.planning.preferences import preference_space
from prefstudy.session.page import QueryPage
from prefstudy.session.query import open_session
import tempfile
study = load_config({str(ROOT / "configs/smoke.yaml")!r})
pool = load_pool(stage_dir(study.name, "02_trajectory_pool") / "trajectory_pool.json")
users = stage_dir(study.name, "03_simulated_users")
costs = np.asarray(load_npz(users / "costs.npz")["costs"])
session = open_session(study, {{"session": ""}}, tempfile.mkdtemp(), candidates=test_query_pool(pool.episode_index, costs, study),
                       choice=load_choice_model(users), assumed_beta=10.0, strategy="information_gain", episode=0, queries=10,
                       rng=np.random.default_rng(0))
page = QueryPage(session, pool, preference_space(study), experimenter=True)
page.agree(); page.start(); page.view.query.drawn_at -= 1; page.click("left")
assert len(session.session.answers) == 1 and len(bytes(page.view.query.left.value)) > 10_000
print(sorted(m for m in ("matplotlib", "matplotlib.pyplot", "torch") if m in sys.modules))
"""
    result = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=300,
                            env={**__import__("os").environ, "MPLBACKEND": "module://matplotlib_inline.backend_inline"})
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().splitlines()[-1] == "['matplotlib']"


def test_a_querys_two_storyboards_share_one_scale(smoke_chain):
    """The shorter plan is drawn at the longer one's height, so A and B compare at one scale."""
    import re

    from prefstudy.session.drawings import storyboards_svg

    pool = _pool(smoke_chain)
    lengths = [len(t.steps) for t in pool.trajectories]
    short, long = int(np.argmin(lengths)), int(np.argmax(lengths))
    sizes = [re.search(rb'width="([0-9.]+)pt" height="([0-9.]+)pt"', svg).groups() for svg in storyboards_svg(pool, (short, long), ("A", "B"))]
    alone = re.search(rb'height="([0-9.]+)pt"', storyboards_svg(pool, (short,), ("A",))[0]).group(1)
    assert sizes[0] == sizes[1] and float(alone) < float(sizes[0][1])
