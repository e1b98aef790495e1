"""Sub-commands of the ``tsymp`` CLI (see :mod:`planners.cli`)."""

from __future__ import annotations

import argparse

from planners.extras import require_extra
from tsymp_env.builtins import make_scenario
from tsymp_env.scenario import Scenario


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds ``--scenario NAME|FILE``, ``--agents M`` and ``--drag K``, shared by every command."""
    parser.add_argument("--scenario", required=True, metavar="NAME|FILE",
                        help="built-in scenario name (see `tsymp scenarios`) or JSON file")
    parser.add_argument("--agents", type=int, default=None, metavar="M",
                        help="number of drones (room_swap only)")
    parser.add_argument("--drag", type=float, default=None, metavar="K",
                        help="drag coefficient k (default: the scenario's)")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario named by the arguments of `add_scenario_arguments`."""
    return make_scenario(args.scenario, n_agents=args.agents, drag=args.drag)


def gif_path(text: str) -> str:
    """The ``--gif OUT.gif`` argument type: a path ending in ``.gif``.

    Raises:
        argparse.ArgumentTypeError: On another suffix (imageio would write that format).
    """
    if not text.lower().endswith(".gif"):
        raise argparse.ArgumentTypeError(f"--gif must be a path ending in .gif, got {text!r}")
    return text


def require_gif_writer() -> None:
    """Fails before any work when ``--gif`` could not be written (imageio, extra ``render``).

    Raises:
        MissingExtraError: If imageio is not installed.
    """
    require_extra("render", "imageio", feature="--gif")
