"""``covert-uav``: one entry point, one subcommand per job.

Each command module exposes ``register(subparsers)``, which adds its
subcommand(s) and sets ``func`` on the parser; modules are listed in
:data:`COMMAND_MODULES` and imported when the tool starts (heavy imports such
as torch stay inside the command functions).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__

COMMAND_MODULES = [
    "covert_uav.cmd_simulate",
    "covert_uav.cmd_predictors",
    "covert_uav.cmd_eval",
    "covert_uav.cmd_benchmark",
    "covert_uav.cmd_rl",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="covert-uav",
        description="Covert communication under UAV surveillance: simulator, predictors, power controllers.",
    )
    parser.add_argument("--version", action="version", version=f"covert-uav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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
