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
      if (wide > room + 1 && !/scroll(s)? sideways/.test(area.textContent))
        problems.push(`${where}: a table ${Math.round(wide)} px wide in an output area of ${Math.round(room)} px`);
    }
  }
  return problems;
}"""
SIZES = {"1600x1000": (1600, 1000), "1366x768": (1366, 768)}
SCREENSHOTS = ROOT / "runs/screenshots"  # the test's artifacts (not committed; runs/ is ignored)


def wait_until_serving(url: str, seconds: float = 60.0) -> bool:
    """Whether a Jupyter server (JupyterLab, Voilà) at ``url`` answers its status within ``seconds``."""
    deadline = time.time() + seconds
    while time.time() < deadline:
        try:
            urllib.request.urlopen(f"{url}/api/status", timeout=1)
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
    fixture = json.loads(NOTEBOOKS[0].read_text())
    fixture["cells"] = [fixture["cells"][0], *fault_cells()]
    (root / "faults").mkdir()  # apart from notebooks/, so the file browser in the screenshots lists only the chain's
    (root / "faults/faults.ipynb").write_text(json.dumps(fixture))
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
    server.wait(timeout=20)


def fault_cells() -> list[dict]:
    """What the check must catch: a 100-row DataFrame cut to "..." by pandas, a table far wider
    than any window, a stderr output, and a cell that saves a figure but shows none."""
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
            cell(4, "save_figure(fig, figures / 'x.png')", [])]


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


@pytest.mark.parametrize("size", SIZES, ids=str)
@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_committed_notebook_reads_whole(lab, notebook, size):
    url, browser, _ = lab
    page = open_notebook(browser, url, notebook, SIZES[size])
    try:
        problems = page.evaluate(CHECK)
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        page.evaluate(f"() => ({CURRENT}).querySelector('.jp-Cell').scrollIntoView()")
        page.wait_for_timeout(200)
        page.screenshot(path=str(SCREENSHOTS / f"{notebook.stem}_{size}.png"))
        assert problems == []
        if notebook.stem.startswith("06") and size == "1600x1000":
            screenshot_table1(page)
    finally:
        page.close()


def screenshot_table1(page) -> None:
    """`figures/default/notebook06_table1.png`: the window at 1600x1000, scrolled so that Table I
    (its TPR and AOR halves, one output) starts at the top; fails unless both halves are whole in view."""
    no = page.get_by_role("button", name="No", exact=True)  # JupyterLab's "notified about news?" toast
    if no.count():
        no.first.click()
    box = page.evaluate("""async () => {
      const root = """ + CURRENT + """;
      const caption = [...root.querySelectorAll('.jp-OutputArea-output table caption')].find(c => c.textContent.startsWith('TPR'));
      const output = caption.closest('.jp-OutputArea-output');
      output.scrollIntoView({block: 'start'});
      await new Promise(r => setTimeout(r, 300));
      const tables = [...output.querySelectorAll('table')].map(t => t.getBoundingClientRect());
      const panel = root.querySelector('.jp-WindowedPanel-outer').getBoundingClientRect();
      return {tables: tables.length, top: Math.min(...tables.map(t => t.top)), bottom: Math.max(...tables.map(t => t.bottom)),
              right: Math.max(...tables.map(t => t.right)), panel: [panel.top, panel.bottom, panel.right]};
    }""")
    assert box["tables"] == 2, box
    top, bottom, right = box["panel"]
    assert box["top"] >= top and box["bottom"] <= bottom and box["right"] <= right, f"Table I is not whole in the window: {box}"
    page.screenshot(path=str(ROOT / "figures/default/notebook06_table1.png"))


def test_the_check_catches_each_fault(lab):
    url, browser, root = lab
    page = open_notebook(browser, url, root / "faults/faults.ipynb", SIZES["1366x768"], folder="faults")
    try:
        problems = "\n".join(page.evaluate(CHECK))
    finally:
        page.close()
    assert 'cell 2: a table cut with "…"' in problems
    assert "cell 3: a table" in problems and "px wide in an output area of" in problems
    assert "cell 4: a stderr output" in problems
    assert "cell 5 saves a figure but shows no image" in problems
