"""The README and docs/*.md say what the code does: every relative link and image resolves,
every page is reachable from the README, and the lists the docs give of presets and info keys
are the code's (read from the code, so a key added to the simulator must be documented)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import covert_env
from covert_env.config import PRESETS

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)|<img src=\"([^\"]+)\"")
HEADING = re.compile(r"^#+ (.+)$", re.M)


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def info_keys() -> list[str]:
    """The info contract as the simulator returns it (the single env's keys)."""
    env = covert_env.CovertCommEnv(preset="paper", predictor="oracle")
    _, info = env.reset(seed=0)
    return list(info)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_relative_link_and_anchor_resolves(page):
    text = page.read_text()
    for match in LINK.finditer(text):
        target = match.group(1) or match.group(2)
        if target.startswith(("http://", "https://", "mailto:")):
            continue
        path, _, fragment = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        assert file.exists(), f"{page.name}: link {target!r} points to {file}, which does not exist"
        if fragment and file.suffix == ".md":
            anchors = {anchor(h) for h in HEADING.findall(file.read_text())}
            assert fragment in anchors, f"{page.name}: link {target!r}: no heading #{fragment} in {file.name}"


def test_every_docs_page_is_linked_from_the_readme():
    readme = (ROOT / "README.md").read_text()
    for page in PAGES[1:]:
        assert f"](docs/{page.name})" in readme, f"docs/{page.name} is not linked from README.md"


def test_environments_page_lists_every_info_key_and_preset():
    text = (ROOT / "docs" / "environments.md").read_text()
    listed = text.split("<!-- info-keys -->")[1].split("<!-- /info-keys -->")[0]
    documented = re.findall(r"`(\w+)`", listed)
    assert sorted(set(documented)) == sorted(info_keys()), "docs/environments.md's info list differs from the code"
    presets = text.split("## Configuration and presets")[1].split("\n## ")[0]
    for name in PRESETS:
        assert f"`{name}`" in presets, f"preset {name} is not described in docs/environments.md"


def test_a_page_that_links_a_missing_file_fails(tmp_path):
    """The link check can fail: a page pointing at a file that is not there."""
    page = tmp_path / "page.md"
    page.write_text("see [the model](nope.md)\n")
    with pytest.raises(AssertionError, match="does not exist"):
        test_every_relative_link_and_anchor_resolves(page)
