"""The ``tsymp`` command line: one sub-command per module of :mod:`planners.commands`.

Each command module defines ``register(subparsers)``, which adds its parser and
sets ``func`` (called with the parsed arguments, returning an exit status). A
command that needs an optional extra checks it with
:func:`planners.extras.require_extra` before its work starts; :func:`main` prints
any missing extra, and the errors of bad input, on one line with exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import platform
import sys
from collections.abc import Sequence
from typing import Any

from planners.extras import missing_extra

__all__ = ["main", "version_text"]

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


def version_text() -> str:
    """The versions of tsymp, Python and JAX, and JAX's backend and devices (for bug reports)."""
    try:
        tsymp = importlib.metadata.version("tsymp")
    except importlib.metadata.PackageNotFoundError:
        tsymp = "unknown (not installed; run `pip install -e .`)"
    import jax
    import jaxlib

    lines = [f"tsymp {tsymp}", f"python {platform.python_version()} ({platform.platform()})",
             f"jax {jax.__version__}, jaxlib {jaxlib.__version__}"]
    try:
        devices = jax.devices()
        lines.append(f"jax backend {jax.default_backend()}, devices: " + ", ".join(
            f"{d.platform}:{d.id} ({d.device_kind})" for d in devices))
    except RuntimeError as err:  # e.g. JAX_PLATFORMS names a backend this machine lacks
        lines.append(f"jax backend unavailable: {err}")
    return "\n".join(lines)


class _VersionAction(argparse.Action):
    """``--version``: computed when asked (importing JAX and listing devices takes time)."""

    def __init__(self, option_strings: Sequence[str], dest: str = argparse.SUPPRESS,
                 default: Any = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, default=default, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        print(version_text())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tsymp", description="Multi-drone path planning with TSympOCNet, and a "
                                  "PettingZoo drone-swarm environment.")
    parser.add_argument("--version", action=_VersionAction,
                        help="print the versions of tsymp and JAX, JAX's backend and devices")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``tsymp`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ImportError as err:
        missing = missing_extra(err)
        if missing is None:
            raise
        print(f"tsymp {args.command}: {missing}", file=sys.stderr)
        return 2
    except (ValueError, KeyError, FileNotFoundError, RuntimeError) as err:
        print(f"tsymp {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
