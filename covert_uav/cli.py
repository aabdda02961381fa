"""``covert-uav``: one entry point, one subcommand per job.

Each command module ``cmd_<command>.py`` (or ``cmd_<family>.py`` for a few related
commands) exposes ``register(subparsers)``,
which adds its subcommand(s) and sets ``func`` on the parser; a command
module parses arguments, calls the library (:mod:`covert_uav.evaluation`,
:mod:`covert_uav.benchmark`, ...), prints and writes, nothing more. Modules
are listed in :data:`COMMAND_MODULES` and imported when the tool starts
(heavy imports such as torch stay inside the command functions). Every
subcommand's help shows each option's default.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

COMMAND_MODULES = [
    "covert_uav.cmd_simulate",
    "covert_uav.cmd_benchmark",
    "covert_uav.cmd_reproduce",
    "covert_uav.cmd_eval_predictors",
    "covert_uav.cmd_train_gkae",
    "covert_uav.cmd_fit_gate",
    "covert_uav.cmd_rl",
]


class CommandParser(argparse.ArgumentParser):
    """A subcommand's parser: its help lists every option's default."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="covert-uav",
        description="Covert communication under UAV surveillance: simulator, predictors, power controllers.",
    )
    parser.add_argument("--version", action="version", version=f"covert-uav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=CommandParser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # what a command records as its own command line
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, ImportError) as err:
        print(f"covert-uav {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
