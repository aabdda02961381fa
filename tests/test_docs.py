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


#: a repository path in an inline code span, e.g. `predictors/tracking/tracker.py` (placeholders skipped)
REPO_PATH = re.compile(r"`((?:covert_env|predictors|baselines|covert_uav|benchmarks|examples|tools|tests|docs)/[\w/.\-]*)`")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_repository_path_a_page_names_exists(page):
    for path in REPO_PATH.findall(page.read_text()):
        assert (ROOT / path.rstrip("/")).exists(), f"{page.name} names `{path}`, which is not in the repository"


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


#: pages whose Python blocks run here as written (extending.md's are tests/test_extending.py's recipes;
#: integrations.md's need each RL library and a long training, and examples/ holds the tested form)
SNIPPET_PAGES = ("README.md", "environments.md", "benchmark.md")


def python_blocks(page: Path) -> list[str]:
    return [m.group(1) for m in re.finditer(r"^```python\n(.*?)^```", page.read_text(), re.M | re.S)]


@pytest.mark.parametrize("name", SNIPPET_PAGES)
def test_the_python_snippets_of_the_front_pages_run_as_written(name, tmp_path, monkeypatch):
    page = next(p for p in PAGES if p.name == name)
    blocks = python_blocks(page)
    assert blocks, f"{name} has no Python block"
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        code = re.sub(r"\bsteps=\d+", "steps=40", code)  # episode length: the one budget shrunk
        exec(compile(code, f"{name} snippet", "exec"), {"__name__": "__snippet__"})


def test_env_docstrings_list_every_preset_and_every_info_key_of_the_code():
    """The docstrings' lists are generated from covert_env.env_args.PRESET_DOC and INFO_DOC; these
    must hold exactly the code's presets and the keys each environment's info really has."""
    import gymnasium as gym

    from covert_env.env_args import INFO_DOC, PRESET_DOC
    from covert_env.vector_env import CovertCommVectorEnv

    keys = info_keys()
    assert list(PRESET_DOC) == list(PRESETS), "covert_env.env_args.PRESET_DOC must describe every preset, in order"
    assert list(INFO_DOC) == keys, "covert_env.env_args.INFO_DOC must describe every info key, in order"
    parallel = covert_env.parallel_env(preset="paper")
    _, infos = parallel.reset(seed=0)
    assert all(list(info) == keys for info in infos.values())
    venv = gym.make_vec("covert_env:CovertComm-v0", num_envs=2)
    _, batch = venv.reset(seed=0)
    assert [k for k in batch if not k.startswith("_")] == keys
    for cls in (covert_env.CovertCommEnv, covert_env.CovertParallelEnv, CovertCommVectorEnv):
        for name in [*PRESETS, *keys]:
            assert f"``{name}``" in cls.__doc__, f"{cls.__name__}'s docstring does not name ``{name}``"
        assert "INFO_CONTRACT" not in cls.__doc__ and "PRESET_LIST" not in cls.__doc__
