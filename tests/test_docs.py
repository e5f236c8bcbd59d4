"""The README is a guide and docs/ holds the details: every link between them must lead somewhere.

Checked: every relative link and image in README.md, CHANGELOG.md and docs/*.md names a file or folder
of the repository (anchors are not checked), the README stays short, the default run's Table I in
docs/results.md is the one the chain wrote, and no page points to an issue tracker outside the
repository.
"""

import re
from pathlib import Path

import pytest

from tests.conftest import ROOT

PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)
CODE = re.compile(r"`[^`\n]*`")
LINK = re.compile(r"!?\[[^\]\n]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
HTML = re.compile(r"<(?:img|a)\b[^>]*?\b(?:src|href)=\"([^\"]+)\"", re.I)


def targets(text: str) -> list[str]:
    """The link and image targets of a markdown text, outside code blocks and code spans."""
    prose = CODE.sub("", FENCE.sub("", text))
    return LINK.findall(prose) + HTML.findall(prose)


def is_relative(target: str) -> bool:
    return not re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) and not target.startswith(("#", "//"))


def test_the_link_finder_sees_links_and_images_but_not_code():
    text = "[a](docs/a.md#x) ![b](figures/b.png) <img src=\"c.png\">\n`[no](x.md)`\n```\n[no](y.md)\n```\n[w](https://e.org)"
    found = targets(text)
    assert found == ["docs/a.md#x", "figures/b.png", "https://e.org", "c.png"]
    assert [t for t in found if is_relative(t)] == ["docs/a.md#x", "figures/b.png", "c.png"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_image_resolves(page: Path):
    assert page.exists(), f"{page.relative_to(ROOT)} is missing"
    broken = []
    for target in targets(page.read_text()):
        if not is_relative(target):
            continue
        path = target.split("#", 1)[0].split("?", 1)[0]
        if not path:
            continue
        resolved = (page.parent / path).resolve()
        if not resolved.exists() or ROOT.resolve() not in resolved.parents:
            broken.append(target)
    assert not broken, f"{page.relative_to(ROOT)}: links that lead nowhere in the repository: {broken}"


def test_the_readme_is_a_guide_of_at_most_300_lines():
    lines = (ROOT / "README.md").read_text().count("\n")
    assert lines <= 300, f"README.md has {lines} lines; the details belong in docs/"


def test_the_readme_links_every_docs_page():
    readme = (ROOT / "README.md").read_text()
    missing = [p.name for p in sorted((ROOT / "docs").glob("*.md")) if f"docs/{p.name}" not in targets(readme)]
    assert not missing, f"docs pages the README does not link: {missing}"


def test_the_results_page_embeds_the_default_table_verbatim():
    table = (ROOT / "figures/default/table1.md").read_text()
    assert table.strip() in (ROOT / "docs/results.md").read_text()


def test_no_page_points_to_an_issue_tracker_outside_the_repository():
    hits = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in PAGES for m in re.finditer(r"\bissues? \d+", p.read_text(), re.I)]
    assert not hits, hits
