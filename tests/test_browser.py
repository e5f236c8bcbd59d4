"""The committed notebooks as a reader sees them: JupyterLab from .venv in headless Chromium
(Debian's, driven by Playwright; no browser download). Skipped with a reason when Chromium
or Playwright is missing — `make test` installs both first."""

import json
import shutil
import socket
import subprocess
import sys
import time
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

# What the page must not show, checked in the browser (returns one line per problem).
CURRENT = "[...document.querySelectorAll('.jp-NotebookPanel')].find(p => !p.classList.contains('lm-mod-hidden'))"
CHECK = """() => {
  const problems = [];
  const root = """ + CURRENT + """;
  if (!root) return ['no notebook is open'];
  const cells = [...root.querySelectorAll('.jp-Notebook .jp-Cell')];
  if (!cells.length || !cells[0].classList.contains('jp-MarkdownCell') || !cells[0].querySelector('h1'))
    problems.push('the first cell is not the notebook heading');
  for (const e of root.querySelectorAll('.jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"], .jp-RenderedText[data-mime-type="application/vnd.jupyter.error"]'))
    if (e.closest('.jp-OutputArea-child') && e.textContent.includes('Traceback')) problems.push('an error output: ' + e.textContent.slice(0, 80));
  for (const td of root.querySelectorAll('.jp-OutputArea table td, .jp-OutputArea table th'))
    if (['…', '...'].includes(td.textContent.trim())) { problems.push('a table cut with "…"'); break; }
  for (const img of root.querySelectorAll('.jp-OutputArea img'))
    if (!(img.complete && img.naturalWidth > 0)) problems.push('an image that did not load');
  return problems;
}"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """JupyterLab on a free loopback port, no token, serving a copy of notebooks/."""
    root = tmp_path_factory.mktemp("lab")
    shutil.copytree(ROOT / "notebooks", root / "notebooks")
    fixture = json.loads(NOTEBOOKS[0].read_text())
    fixture["cells"] = [fixture["cells"][0], cut_table_cell()]
    (root / "notebooks/cut_table.ipynb").write_text(json.dumps(fixture))
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "jupyter", "lab", "--no-browser", f"--port={port}", "--ServerApp.ip=127.0.0.1", "--allow-root",
         "--IdentityProvider.token=", f"--ServerApp.root_dir={root}", "--LabApp.extension_manager=readonly",
         "--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    for _ in range(120):
        try:
            urllib.request.urlopen(f"{url}/api/status", timeout=1)
            break
        except OSError:
            time.sleep(0.5)
    else:
        server.kill()
        pytest.fail("JupyterLab did not start")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                                                                     "--disable-component-update", "--disable-sync"])
        yield url, browser, root
        browser.close()
    server.terminate()
    server.wait(timeout=20)


def cut_table_cell() -> dict:
    """A 100-row DataFrame shown plainly: pandas cuts it to its first and last rows and a row of "..."."""
    import pandas as pd

    frame = pd.DataFrame({"a": range(100), "b": range(100)})
    with pd.option_context("display.max_rows", 10):
        html = frame._repr_html_()
    return {"cell_type": "code", "execution_count": 1, "id": "cut", "metadata": {}, "source": ["frame"],
            "outputs": [{"output_type": "execute_result", "execution_count": 1, "metadata": {},
                         "data": {"text/html": html, "text/plain": "frame"}}]}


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


def open_notebook(browser, url: str, path: Path):
    """Open a notebook and wait until every cell and every output is rendered."""
    cells, outputs = expected_counts(path)
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    page.goto(f"{url}/lab/tree/notebooks/{path.name}?reset", wait_until="domcontentloaded")  # ?reset: no other notebook open
    page.wait_for_function(f"() => ({CURRENT})?.querySelectorAll('.jp-Cell').length >= {cells}", timeout=90_000)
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
    url, browser, _ = lab
    page = open_notebook(browser, url, notebook)
    try:
        assert page.evaluate(CHECK) == []
        if notebook.stem.startswith("06"):
            page.set_viewport_size({"width": 3000, "height": 1400})  # Table I whole, without a scroll bar
            no = page.get_by_role("button", name="No", exact=True)  # JupyterLab's "notified about news?" toast
            if no.count():
                no.first.click()
            page.wait_for_timeout(300)
            table = page.locator(".jp-NotebookPanel:not(.lm-mod-hidden) .jp-Cell", has=page.locator("table", has_text="Single Target")).first
            table.scroll_into_view_if_needed()
            table.screenshot(path=str(ROOT / "figures/default/notebook06_table1.png"))
    finally:
        page.close()


def test_the_check_fails_on_a_cut_table(lab):
    url, browser, root = lab
    page = open_notebook(browser, url, root / "notebooks/cut_table.ipynb")
    try:
        assert 'a table cut with "…"' in page.evaluate(CHECK)
    finally:
        page.close()
