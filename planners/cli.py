"""The ``tsymp`` command line: one sub-command per module of :mod:`planners.commands`.

Each command module defines ``register(subparsers)``, which adds its parser and
sets ``func`` (called with the parsed arguments, returning an exit status).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

__all__ = ["main"]

# Sub-command modules, in the order `tsymp --help` lists them.
COMMANDS = (
    "planners.commands.scenarios",
    "planners.commands.rollout",
    "planners.commands.plan",
    "planners.commands.demo",
    "planners.commands.evaluate",
    "planners.commands.train_rl",
    "planners.commands.compare",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tsymp", description="Multi-drone path planning with TSympOCNet, and a "
                                  "PettingZoo drone-swarm environment.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tsymp`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, KeyError, FileNotFoundError, RuntimeError) as err:
        print(f"tsymp {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
