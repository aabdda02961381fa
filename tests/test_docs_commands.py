"""Every command a reader copies from README.md or docs/*.md runs, so a recipe cannot drift
from the CLI: each fenced ``covert-uav ...`` and ``python ...`` line is run here, the page's
lines in order in one scratch folder (a dataset made by one line is trained on by the next),
with its budget options shrunk (:data:`TINY`); a line too long for a test is marked in its
page ``<!-- long-running: COMMAND; covered by: TEST -->``, and TEST (a test of this suite, or
``.ci/run``) must exist. Inline ``covert-uav ...`` spans in the prose name only options the
command has.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from covert_uav import cli

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(?P<lang>\w*)\n(?P<body>.*?)^```", re.M | re.S)
MARKER = re.compile(r"<!-- long-running: (?P<command>.+?); covered by: (?P<by>\S+) -->")
INLINE = re.compile(r"`(covert-uav [^`]+)`")

#: per command, the options that shrink its budget: each replaces the doc's value or is added
#: (None: a flag). A fenced command without an entry here, and not marked long-running, fails.
TINY: dict[str, dict[str, str | None]] = {
    "benchmark": {"--episodes": "2", "--steps": "5", "--frontiers": "none", "--workers": "1", "--no-progress": None,
                  "--no-plots": None},
    "simulate": {"--steps": "20", "--no-plot": None},
    "reproduce": {"--quick": None},
    "eval-predictors": {"--flights": "2", "--sensed-flights": "2", "--noise-levels": "1", "--swarm-sizes": "4",
                        "--no-plots": None},
    "make-dataset": {"--flights": "2", "--val-flights": "1", "--test-flights": "1", "--flight-steps": "120",
                     "--max-uavs": "4"},
    "train-gkae": {"--epochs": "1", "--quiet": None},
    "eval-family": {"--preset-flights": "2"},
    "sweep-koopman-dim": {"--dims": "2", "--epochs": "1", "--quiet": None},
    "train-rl": {"--timesteps": "160", "--n-envs": "2", "--n-steps": "80", "--episode-steps": "80",
                 "--batch-size": "80", "--eval-envs": "2", "--eval-steps": "10", "--no-progress": None},
    "eval-rl": {"--seeds": "1", "--steps": "10"},
    "benchmarks/rl_results.py": {"--episodes": "2", "--steps": "5"},
    "benchmarks/rl_learning_curves.py": {"--out": "rl_learning_curves.png"},
    "benchmarks/step_profile.py": {"--num-envs": "2"},
    "benchmarks/step_phases.py": {"--num-envs": "2", "--num-nodes": "6", "--num-uavs": "2", "--repeats": "1",
                                  "--rounds": "1"},
    "benchmarks/batch_scaling.py": {"--sizes": "2,4", "--pairs": "1", "--windows": "1", "--repeats": "1",
                                    "--num-nodes": "6", "--num-uavs": "2"},
    "benchmarks/instant_errors.py": {"--flights": "1", "--uavs": "2", "--forecasters": "constant_turn,gkae+tracker:round8"},
    "benchmarks/first_instant_tradeoff.py": {"--flights": "1", "--uavs": "2", "--steps": "240", "--members": "scatter"},
}


@dataclass(frozen=True)
class DocCommand:
    page: Path
    text: str            # the line as the reader sees it, without a trailing comment
    argv: tuple[str, ...]

    @property
    def name(self) -> str:
        """The subcommand (``covert-uav NAME``) or the script (``python PATH``)."""
        return self.argv[1]


def fenced_commands(page: Path) -> list[DocCommand]:
    """The page's fenced command lines (not Python code blocks), in order; of
    ``pip install ... && covert-uav benchmark`` the part after the last ``&&``."""
    out = []
    for block in FENCE.finditer(page.read_text()):
        if block["lang"] == "python":
            continue
        for line in block["body"].splitlines():
            text = line.split(" #")[0].split("&&")[-1].strip()
            if text.startswith(("covert-uav ", "python ")) or text in ("covert-uav", "python"):
                out.append(DocCommand(page, text, tuple(shlex.split(text))))
    return out


def long_running(page: Path) -> dict[str, str]:
    """The page's markers: command line -> what covers it."""
    return {m["command"].strip(): m["by"] for m in MARKER.finditer(page.read_text())}


def shrink(argv: tuple[str, ...]) -> list[str]:
    """``argv`` with :data:`TINY`'s options of its command put in (replaced or added)."""
    out, tiny = list(argv), TINY[argv[1]]
    for option, value in tiny.items():
        if option in out:
            i = out.index(option)
            if value is not None:
                out[i + 1] = value
        else:
            out += [option] if value is None else [option, value]
    return out


def run_command(command: DocCommand, cwd: Path) -> None:
    argv = shrink(command.argv)
    if argv[0] == "covert-uav":
        assert cli.main(argv[1:]) == 0, f"{command.page.name}: `{command.text}` (run as {argv}) failed"
        return
    script = ROOT / argv[1]
    assert script.is_file(), f"{command.page.name}: `{command.text}`: no script {script}"
    done = subprocess.run([sys.executable, str(script), *argv[2:]], cwd=cwd, capture_output=True, text=True,
                          env={**__import__("os").environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"})
    assert done.returncode == 0, f"{command.page.name}: `{command.text}` failed:\n{done.stderr[-2000:]}"


def covered(by: str, command: str) -> bool:
    """``tests/FILE.py::TEST`` names a test of this suite; ``.ci/run`` runs the command verbatim."""
    if by == ".ci/run":
        return command in (ROOT / ".ci" / "run").read_text()
    file, _, test = by.partition("::")
    path = ROOT / file
    return path.is_file() and bool(test) and re.search(rf"^def {re.escape(test)}\(", path.read_text(), re.M) is not None


PAGES_WITH_COMMANDS = [p for p in PAGES if fenced_commands(p)]


def test_every_fenced_command_is_run_here_or_marked_long_running_with_what_covers_it():
    for page in PAGES:
        marked = long_running(page)
        texts = [c.text for c in fenced_commands(page)]
        for command, by in marked.items():
            assert command in texts, f"{page.name}: marker for `{command}`, which is no fenced line of the page"
            assert covered(by, command), f"{page.name}: `{command}` is said to be covered by {by}, which does not exist"
        for c in fenced_commands(page):
            assert c.text in marked or c.name in TINY, (
                f"{page.name}: `{c.text}`: add its budget options to TINY in {Path(__file__).name}, "
                "or mark it <!-- long-running: ...; covered by: ... -->")


@pytest.mark.parametrize("page", PAGES_WITH_COMMANDS, ids=lambda p: p.name)
def test_the_fenced_commands_of_each_page_run_in_order_on_tiny_budgets(page, tmp_path, monkeypatch):
    import torch

    monkeypatch.chdir(tmp_path)
    torch.set_num_threads(1)
    marked = long_running(page)
    ran = 0
    for command in fenced_commands(page):
        if command.text in marked:
            continue
        run_command(command, tmp_path)
        ran += 1
    assert ran > 0 or marked


def test_inline_commands_name_only_options_the_command_has():
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices
    for page in PAGES:
        for span in INLINE.findall(page.read_text()):
            words = span.split()
            if len(words) < 2 or words[1] not in commands:
                continue  # `covert-uav COMMAND --help` and the like
            known = set(commands[words[1]]._option_string_actions)
            for word in words[2:]:
                option = word.split("=")[0]
                if option.startswith("--"):
                    assert option in known, f"{page.name}: `{span}`: covert-uav {words[1]} has no option {option}"


def test_shrink_replaces_the_docs_budget_and_keeps_everything_else():
    argv = ("covert-uav", "make-dataset", "--out", "data/x.npz", "--flights", "200")
    assert shrink(argv) == ["covert-uav", "make-dataset", "--out", "data/x.npz", "--flights", "2", "--val-flights",
                            "1", "--test-flights", "1", "--flight-steps", "120", "--max-uavs", "4"]


def test_a_recipe_with_an_option_the_cli_lacks_fails(tmp_path):
    """The runner can fail: the old docs/extending.md line, with ``--presets``, is refused."""
    page = tmp_path / "page.md"
    page.write_text("```bash\ncovert-uav make-dataset --out data/x.npz --presets paper,flocking --flights 200\n```\n")
    (command,) = fenced_commands(page)
    with pytest.raises(SystemExit):
        run_command(command, tmp_path)
