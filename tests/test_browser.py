"""The committed notebooks as a reader sees them: JupyterLab from .venv in headless Chromium
(Debian's, driven by Playwright; no browser download). Skipped with a reason when Chromium
or Playwright is missing — `make test` installs both first."""

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from tests.conftest import ROOT

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
pytest.importorskip("playwright.sync_api", reason="playwright is not installed (make test installs it)")
if not Path(CHROMIUM).is_file():
    pytest.skip("Debian's chromium is not installed (make test installs it)", allow_module_level=True)

from playwright.sync_api import sync_playwright  # noqa: E402

NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))

# What the page must not show, checked in the browser cell by cell, each scrolled into view
# (JupyterLab skips the layout of cells out of view); returns one line per problem.
CURRENT = "[...document.querySelectorAll('.jp-NotebookPanel')].find(p => !p.classList.contains('lm-mod-hidden'))"
CHECK = """async () => {
  const problems = [];
  const root = """ + CURRENT + r""";
  if (!root) return ['no notebook is open'];
  const cells = [...root.querySelectorAll('.jp-Notebook .jp-Cell')];
  if (!cells.length || !cells[0].classList.contains('jp-MarkdownCell') || !cells[0].querySelector('h1'))
    problems.push('the first cell is not the notebook heading');
  const tab = document.querySelector('.lm-DockPanel .lm-TabBar-tab.lm-mod-current');
  if (tab && tab.classList.contains('jp-mod-dirty')) problems.push('the notebook shows as modified on open');
  for (const [n, cell] of cells.entries()) {
    cell.scrollIntoView({block: 'start'});
    await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)));
    const source = cell.querySelector('.jp-InputArea .cm-content')?.textContent || '';
    const where = `cell ${n + 1}`;
    if (cell.classList.contains('jp-CodeCell') && /save_figure\(/.test(source) && !cell.querySelector('.jp-OutputArea img'))
      problems.push(`${where} saves a figure but shows no image`);
    for (const e of cell.querySelectorAll('.jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]'))
      problems.push(`${where}: a stderr output: ` + e.textContent.slice(0, 60));
    for (const td of cell.querySelectorAll('.jp-OutputArea table td, .jp-OutputArea table th'))
      if (['…', '...'].includes(td.textContent.trim())) { problems.push(`${where}: a table cut with "…"`); break; }
    for (const img of cell.querySelectorAll('.jp-OutputArea img'))
      if (!(img.complete && img.naturalWidth > 0)) problems.push(`${where}: an image that did not load`);
    for (const table of cell.querySelectorAll('.jp-OutputArea-output table')) {
      const area = table.closest('.jp-OutputArea-output');
      const wide = table.getBoundingClientRect().width, room = area.getBoundingClientRect().width;
      if (wide > room + 1)
        problems.push(`${where}: a table ${Math.round(wide)} px wide in an output area of ${Math.round(room)} px`);
    }
  }
  return problems;
}"""
SIZES = {"1600x1000": (1600, 1000), "1366x768": (1366, 768)}
# The test's screenshots, never over a committed figure (runs/ is ignored); PREFSTUDY_SCREENSHOTS names
# another folder (figures/default/ for the README's notebook06_table1.png, on purpose).
SCREENSHOTS = Path(os.environ.get("PREFSTUDY_SCREENSHOTS") or ROOT / "runs/test-artifacts")


def wait_until_serving(url: str, seconds: float = 60.0) -> bool:
    """Whether a Jupyter server (JupyterLab, Voilà) at ``url`` answers its status within ``seconds``."""
    deadline = time.time() + seconds
    while time.time() < deadline:
        try:
            urllib.request.urlopen(f"{url}/api/status", timeout=1)
            return True
        except urllib.error.HTTPError:  # it answers (Voilà refuses /api/status with a 403)
            return True
        except OSError:
            time.sleep(0.5)
    return False


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """JupyterLab on a free loopback port, no token, serving a copy of notebooks/."""
    root = tmp_path_factory.mktemp("lab")
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    (root / "faults").mkdir()  # apart from notebooks/, so the file browser in the screenshots lists only the chain's
    for name, notebook in fault_notebooks(json.loads(NOTEBOOKS[0].read_text())).items():
        (root / "faults" / name).write_text(json.dumps(notebook))
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", f"--port={port}", "--ServerApp.ip=127.0.0.1", "--allow-root",
         "--IdentityProvider.token=", f"--ServerApp.root_dir={root}", "--LabApp.extension_manager=readonly",
         "--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    if not wait_until_serving(url):
        server.kill()
        pytest.fail("JupyterLab did not start")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                                                                     "--disable-component-update", "--disable-sync"])
        yield url, browser, root
        browser.close()
    server.terminate()
    try:
        server.wait(timeout=60)
    except subprocess.TimeoutExpired:  # a loaded machine: JupyterLab's shutdown has taken more than 20 s
        server.kill()
        server.wait()


def fault_notebooks(first: dict) -> dict[str, dict]:
    """Notebooks with what the check must catch, each a copy of ``first`` (a committed notebook):
    ``faults.ipynb``, its heading then :func:`fault_cells`; ``no_heading.ipynb``, whose first
    cell is a markdown paragraph; ``modified_on_open.ipynb``, whose kernelspec is not the one
    JupyterLab writes (so that it rewrites it on open, and marks the notebook modified)."""
    import copy

    faults = copy.deepcopy(first)
    faults["cells"] = [first["cells"][0], *fault_cells()]
    no_heading = copy.deepcopy(first)
    no_heading["cells"] = [{"cell_type": "markdown", "id": "plain", "metadata": {}, "source": ["A paragraph, no heading."]},
                           *first["cells"][1:3]]
    modified = copy.deepcopy(first)
    modified["cells"] = first["cells"][:2]
    modified["metadata"]["kernelspec"] = {"display_name": "Another Python", "language": "python", "name": "python3"}
    return {"faults.ipynb": faults, "no_heading.ipynb": no_heading, "modified_on_open.ipynb": modified}


def fault_cells() -> list[dict]:
    """What the check must catch: a 100-row DataFrame cut to "..." by pandas, a table far wider
    than any window, a stderr output, a cell that saves a figure but shows none, and an image
    that cannot load (its PNG is not one)."""
    import pandas as pd

    frame = pd.DataFrame({"a": range(100), "b": range(100)})
    with pd.option_context("display.max_rows", 10):
        cut = frame._repr_html_()
    wide = pd.DataFrame([[f"value {i}" for i in range(60)]]).to_html()

    def cell(number: int, source: str, outputs: list[dict]) -> dict:
        return {"cell_type": "code", "execution_count": number, "id": f"fault{number}", "metadata": {}, "source": [source],
                "outputs": outputs}

    def html(number: int, text: str) -> dict:
        return {"output_type": "execute_result", "execution_count": number, "metadata": {}, "data": {"text/html": text, "text/plain": "frame"}}

    return [cell(1, "frame", [html(1, cut)]), cell(2, "wide", [html(2, wide)]),
            cell(3, "noisy()", [{"output_type": "stream", "name": "stderr", "text": ["100%|##########| 3/3\n"]}]),
            cell(4, "save_figure(fig, figures / 'x.png')", []),
            cell(5, "broken", [{"output_type": "display_data", "metadata": {},
                                "data": {"image/png": "bm90IGEgcG5nIGF0IGFsbA==", "text/plain": "figure"}}])]


def expected_counts(path: Path) -> tuple[int, int]:
    """Cells, and output areas JupyterLab renders for them (consecutive streams of the same
    name merge into one)."""
    cells = json.loads(path.read_text())["cells"]
    outputs = 0
    for cell in cells:
        previous = None
        for o in cell.get("outputs", []):
            key = ("stream", o.get("name")) if o["output_type"] == "stream" else None
            outputs += key is None or key != previous
            previous = key
    return len(cells), outputs


def open_notebook(browser, url: str, path: Path, size: tuple[int, int] = (1600, 1000), folder: str = "notebooks"):
    """Open a notebook with the file browser open, and wait until every cell and every output
    is rendered."""
    cells, outputs = expected_counts(path)
    page = browser.new_page(viewport={"width": size[0], "height": size[1]})
    page.goto(f"{url}/lab/tree/{folder}/{path.name}?reset", wait_until="domcontentloaded")  # ?reset: no other notebook open
    page.wait_for_function(f"() => ({CURRENT})?.querySelectorAll('.jp-Cell').length >= {cells}", timeout=90_000)
    # a markdown first cell is there before it is rendered (on a busy machine, seconds before): wait until its
    # rendered text is visible, so that the check reads the heading, not an empty cell (a code cell: at once)
    page.wait_for_function(f"""() => {{
      const first = ({CURRENT}).querySelector('.jp-Cell');
      if (!first.classList.contains('jp-MarkdownCell')) return true;
      const shown = first.querySelector('.jp-RenderedMarkdown');
      return !!shown && shown.childElementCount > 0 && shown.getBoundingClientRect().height > 0;
    }}""", timeout=90_000)
    if not page.locator("#filebrowser").is_visible():  # a reader keeps it open
        page.locator(".jp-SideBar.jp-mod-left .lm-TabBar-tab[data-id='filebrowser']").click()
        page.wait_for_selector("#filebrowser", state="visible")
    # JupyterLab renders cells lazily as they scroll into view: walk the notebook until all outputs are there
    page.wait_for_function(f"""async () => {{
      const root = {CURRENT};
      const panel = root.querySelector('.jp-WindowedPanel-outer') || root.querySelector('.jp-Notebook');
      for (let y = 0; y < panel.scrollHeight; y += 800) {{ panel.scrollTop = y; await new Promise(r => setTimeout(r, 30)); }}
      panel.scrollTop = 0;
      return root.querySelectorAll('.jp-OutputArea-child').length >= {outputs};
    }}""", timeout=90_000, polling=1000)
    page.wait_for_timeout(300)
    return page


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_committed_notebook_reads_whole(lab, notebook):
    """Opened once, read at each size in turn (the window resized, every cell walked into view again)."""
    url, browser, _ = lab
    sizes = list(SIZES)
    page = open_notebook(browser, url, notebook, SIZES[sizes[0]])
    try:
        problems = {}
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        for size in sizes:
            width, height = SIZES[size]
            page.set_viewport_size({"width": width, "height": height})
            page.wait_for_function(f"() => window.innerWidth === {width}", timeout=30_000)
            page.wait_for_timeout(500)  # Lumino lays the panels out again on the resize event
            problems[size] = page.evaluate(CHECK)
            page.evaluate(f"() => ({CURRENT}).querySelector('.jp-Cell').scrollIntoView()")
            page.wait_for_timeout(200)
            page.screenshot(path=str(SCREENSHOTS / f"{notebook.stem}_{size}.png"))
            if notebook.stem.startswith("06") and size == "1600x1000" and not problems[size]:
                screenshot_table1(page)
        assert problems == {size: [] for size in sizes}
    finally:
        page.close()


def screenshot_table1(page) -> None:
    """`notebook06_table1.png` (in :data:`SCREENSHOTS`): the window at 1600x1000, scrolled so that Table I's
    TPR (its two parts, the first tables of one output) starts at the top; fails unless both are whole in view."""
    no = page.get_by_role("button", name="No", exact=True)  # JupyterLab's "notified about news?" toast
    if no.count():
        no.first.click()
    box = page.evaluate("""async () => {
      const root = """ + CURRENT + """;
      const caption = [...root.querySelectorAll('.jp-OutputArea-output table caption')].find(c => c.textContent.startsWith('TPR'));
      const output = caption.closest('.jp-OutputArea-output');
      output.scrollIntoView({block: 'start'});
      await new Promise(r => setTimeout(r, 300));
      const tables = [...output.querySelectorAll('table')].filter(t => t.caption && t.caption.textContent.startsWith('TPR'))
        .map(t => t.getBoundingClientRect());
      const panel = root.querySelector('.jp-WindowedPanel-outer').getBoundingClientRect();
      return {tables: tables.length, top: Math.min(...tables.map(t => t.top)), bottom: Math.max(...tables.map(t => t.bottom)),
              right: Math.max(...tables.map(t => t.right)), panel: [panel.top, panel.bottom, panel.right]};
    }""")
    assert box["tables"] == 2, box
    top, bottom, right = box["panel"]
    assert box["top"] >= top - 1 and box["bottom"] <= bottom + 1 and box["right"] <= right + 1, f"Table I is not whole in the window: {box}"
    page.screenshot(path=str(SCREENSHOTS / "notebook06_table1.png"))


def problems_of(lab, name: str) -> list[str]:
    url, browser, root = lab
    page = open_notebook(browser, url, root / "faults" / name, SIZES["1366x768"], folder="faults")
    try:
        if name == "modified_on_open.ipynb":  # JupyterLab rewrites the kernelspec once the kernel has started
            page.wait_for_selector(".lm-DockPanel .lm-TabBar-tab.lm-mod-current.jp-mod-dirty", timeout=60_000)
        return page.evaluate(CHECK)
    finally:
        page.close()


def test_the_check_catches_each_fault(lab):
    """Each of the check's seven problems, shown on a notebook that has it (and only it, for the
    heading and the modified tab)."""
    problems = "\n".join(problems_of(lab, "faults.ipynb"))
    assert 'cell 2: a table cut with "…"' in problems
    assert "cell 3: a table" in problems and "px wide in an output area of" in problems
    assert "cell 4: a stderr output" in problems
    assert "cell 5 saves a figure but shows no image" in problems
    assert "cell 6: an image that did not load" in problems
    assert "the first cell is not the notebook heading" not in problems and "modified on open" not in problems
    assert problems_of(lab, "no_heading.ipynb") == ["the first cell is not the notebook heading"]
    assert problems_of(lab, "modified_on_open.ipynb") == ["the notebook shows as modified on open"]
