"""The CLI's help says what the code does, and its messages help: each default shown in a
subcommand's ``--help`` is the code's default (every option of every subcommand, read from the
parser, so a new option is checked too); a misspelled name gets a did-you-mean; the RL
availability note gives the command that makes the missing file; ``--engine rllib`` needs no
``--kind``; ``eval-predictors`` prints a summary unless ``--full``."""

from __future__ import annotations

import argparse
import re
import shlex
import sys
import types
from pathlib import Path

import pytest

from covert_uav import cli

#: ``(default: X)`` as the formatter writes it, or ``(default X)`` as a help text may
DEFAULT = re.compile(r"\(default:? ")
#: options whose default is None and whose help names what None stands for as a list of values:
#: (command, dest) -> the code's value, as the help must list it
NONE_MEANS = {
    ("benchmark", "scales"): lambda: __import__("covert_uav.frontier", fromlist=["x"]).SCALES,
}


def as_listed(value) -> str:
    """A code value as a help text lists it: 0.25, 2 (not 2.0), names as they are."""
    return f"{value:g}" if isinstance(value, float) else str(value)


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def rendered_help(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The option's help as ``--help`` prints it (defaults filled in), on one line."""
    formatter = parser._get_formatter()
    return " ".join(formatter._expand_help(action).split()) if action.help else ""


def options():
    for command, parser in subcommands().items():
        for action in parser._actions:
            if action.option_strings and action.help is not argparse.SUPPRESS and action.dest != "help":
                yield command, parser, action


def shown_defaults(text: str) -> list[str]:
    """Every default the help text states: what follows each ``(default`` up to its closing
    bracket (brackets inside are balanced)."""
    out = []
    for m in DEFAULT.finditer(text):
        depth, i = 1, m.end()
        while i < len(text) and depth:
            depth += {"(": 1, ")": -1}.get(text[i], 0)
            i += 1
        out.append(text[m.end(): i - 1])
    return out


@pytest.mark.parametrize("command", sorted(subcommands()))
def test_every_default_shown_in_help_is_the_codes_default(command):
    parser = subcommands()[command]
    for cmd, _, action in options():
        if cmd != command:
            continue
        text = rendered_help(parser, action)
        shown = shown_defaults(text)
        name = f"covert-uav {command} {action.option_strings[-1]}"
        assert len(shown) == 1, f"{name}: help states {len(shown)} defaults: {text!r}"
        assert shown[0] == str(action.default), (
            f"{name}: help shows default {shown[0]!r}, the code's is {action.default!r}; let the formatter "
            f"write it, or put what None means after 'None:'")
        if action.default is None and "None: " in text:
            meaning = text.split("None: ", 1)[1].split(" (default")[0]
            if (command, action.dest) in NONE_MEANS:
                expected = NONE_MEANS[(command, action.dest)]()
                listed = [w.strip(" .;") for w in meaning.split(",")]
                assert listed == [as_listed(v) for v in expected], (
                    f"{name}: help says None means {listed}, the code uses {list(expected)}")
            else:
                assert not re.fullmatch(r"[\w.\-]+(, *[\w.\-]+)+", meaning.strip()), (
                    f"{name}: help lists what None means ({meaning!r}) but no test knows the code's value: "
                    f"add it to NONE_MEANS in {__name__}")


def test_a_hand_written_default_that_drifted_is_caught():
    """The check can fail: the old ``benchmark --preset`` text and a doubled default."""
    parser = argparse.ArgumentParser(formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    doubled = parser.add_argument("--engine", default="sb3", help="training library (default sb3)")
    assert shown_defaults(rendered_help(parser, doubled)) == ["sb3", "sb3"]
    old = "margin scales of the sweep, comma list; None: 0,0.5,1,2 (default: None)"
    meaning = old.split("None: ", 1)[1].split(" (default")[0]
    assert [w.strip() for w in meaning.split(",")] != [as_listed(v) for v in NONE_MEANS[("benchmark", "scales")]()]


def test_benchmark_help_names_every_suite_and_the_tasks_episodes():
    from covert_uav.suite import SUITES, Task

    parser = subcommands()["benchmark"]
    actions = {a.dest: a for a in parser._actions}
    suite_help = rendered_help(parser, actions["suite"])
    for name in SUITES:
        assert re.search(rf"\b{name}\b", suite_help), f"benchmark --suite help does not name suite {name!r}"
    assert actions["suite"].default in SUITES
    episodes = re.findall(r"\((\d+)\)", rendered_help(parser, actions["episodes"]))
    assert episodes == [] or episodes == [str(Task.__dataclass_fields__["episodes"].default)]


@pytest.mark.parametrize("argv, expected", [
    (["simulate", "--preset", "hard_flockng", "--steps", "5"], "did you mean 'hard_flocking'"),
    (["benchmark", "--preset", "hrad", "--quick"], "did you mean 'hard'"),
    (["benchmark", "--controllers", "covert_frist", "--quick"], "did you mean 'covert_first'"),
    (["benchmark", "--controllers", "covert_first+gkea", "--quick"], "did you mean 'gkae'"),
    (["simulate", "--predictor", "constant_trun", "--steps", "5"], "did you mean 'constant_turn'"),
    (["eval-predictors", "--predictors", "last_sen"], "did you mean 'last_seen'"),
    (["train-rl", "--preset", "papr", "--timesteps", "10"], "did you mean 'paper'"),
])
def test_a_misspelled_name_on_the_command_line_gets_a_did_you_mean(argv, expected, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert expected in err and re.search(r"expected .*\['\w+', '\w+'", err), err  # the valid names, then the guess


@pytest.mark.parametrize("argv, expected", [
    (["--timesteps", "0"], "--timesteps: env_steps must be at least 1, got 0"),
    (["--algo", "gate", "--timesteps", "0"], "--timesteps: env_steps must be at least 1, got 0"),
    (["--n-steps", "0"], "--n-steps: rollout_steps must be at least 1, got 0"),
    (["--algo", "gate", "--n-steps", "0"], "--n-steps: n_steps must be at least 1, got 0"),
    (["--n-envs", "0"], "--n-envs: num_envs must be at least 1, got 0"),
    (["--gamma", "2"], "--gamma: gamma must be <= 1.0, got 2.0"),
    (["--preset", "papr"], "--preset: unknown preset 'papr'"),
])
def test_train_rl_errors_name_the_option_that_set_the_field(argv, expected, tmp_path, capsys):
    assert cli.main(["train-rl", *argv, "--out", str(tmp_path / "x.pt")]) == 2
    assert expected in capsys.readouterr().err
    assert not (tmp_path / "x.pt").exists()


def test_make_config_and_the_registries_offer_the_same_did_you_mean():
    import baselines
    import predictors
    from covert_env import make_config

    for call, expected in ((lambda: make_config("hard_flockng"), "'hard_flocking'"),
                           (lambda: baselines.get("per_nod"), "'per_node'"),
                           (lambda: predictors.get("gkea"), "'gkae'")):
        with pytest.raises(ValueError, match=f"did you mean {expected}"):
            call()
    with pytest.raises(ValueError) as err:
        make_config("moon")  # nothing close: the valid names, no guess
    assert "did you mean" not in str(err.value) and "'paper'" in str(err.value)


def test_the_rl_note_names_the_missing_row_and_a_command_that_writes_the_file_it_looks_for():
    from baselines.rl_policy import policy_path, train_command
    from covert_uav.benchmark import Resources, pairing
    from covert_env import make_config

    notes = []
    resources = Resources(note=notes.append, progress=False)
    assert resources.plan(pairing("rl_gate", "gkae+tracker"), make_config("hard"), "hard") is None
    (note,) = notes
    assert "row rl_gate+gkae+tracker is not available on this task (preset 'hard')" in note
    line = note.split("make it with `")[1].split("`")[0]
    assert line == train_command("hard", "central", "gkae+tracker")
    args = cli.build_parser().parse_args(shlex.split(line)[1:])
    assert (args.command, args.preset, args.predictor) == ("train-rl", "hard", "gkae+tracker")
    assert Path(args.out).resolve() == policy_path("hard", "central", "gkae+tracker").resolve()
    shared = cli.build_parser().parse_args(shlex.split(train_command("paper", "shared"))[1:])
    assert (shared.kind, shared.preset) == ("shared", "paper") and Path(shared.out).name == "ppo_shared_paper.zip"


def test_train_rl_kind_defaults_to_the_engines_only_kind(monkeypatch):
    from covert_uav import cmd_rl

    seen = {}
    fake = types.ModuleType("baselines.rllib_training")
    fake.train_rllib = lambda spec, out, **kw: (seen.setdefault("spec", spec),
                                                {"env_steps": 0, "wall_s": 1.0, "env_steps_per_s": 0.0})[1]
    monkeypatch.setitem(sys.modules, "baselines.rllib_training", fake)
    assert cli.main(["train-rl", "--engine", "rllib", "--timesteps", "10", "--out", "unused"]) == 0
    assert seen["spec"].kind == "shared"
    assert cmd_rl.DEFAULT_KIND == {"sb3": "central", "rllib": "shared"}
    assert cli.main(["train-rl", "--engine", "rllib", "--kind", "central", "--timesteps", "10"]) == 2


def test_eval_predictors_prints_a_summary_of_the_sensed_rows_and_every_row_with_full():
    from predictors.evaluation.sensed import SENSED_COLUMNS, sensed_summary, sensed_table

    rows = [{"preset": p, "num_uavs": L, "noise_m": n, "predictor": name, "next_step_rms_ratio": r,
             "rmse_m": {"80": 1.0}, "coverage": c}
            for p in ("paper", "patrol") for L in (4, 8) for n in (0.0, 1.0)
            for name, r, c in (("last_seen", 1.0, 0.95), ("constant_turn", 0.1 + n + L / 100 + (p == "patrol"), 0.9))]
    summary = sensed_summary(rows)
    assert [line[0] for line in summary] == ["last_seen", "constant_turn"]
    # constant_turn: noise-free rows 0.14, 0.18, 1.14, 1.18 (median 0.66); noisy 1.14 .. 2.18 (median 1.66)
    assert summary[1][1:] == ["0.660", "1.660", "2.180", "patrol L=8 1 m", "0.90-0.90"]
    assert len(sensed_table(rows)) == len(rows) == 16 and len(SENSED_COLUMNS) == len(sensed_table(rows)[0])
    parser = subcommands()["eval-predictors"]
    assert parser.parse_args([]).full is False and parser.parse_args(["--full"]).full is True
