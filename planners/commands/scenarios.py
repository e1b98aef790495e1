"""``tsymp scenarios``: list the built-in scenarios."""

from __future__ import annotations

import argparse

from tsymp_env.builtins import BUILTIN_SCENARIOS, make_scenario

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("scenarios", help="list the built-in scenarios",
                            description="List the built-in scenarios with M, dim and obstacles.")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    print(f"{'name':<16} {'M':>4} {'dim':>3} {'obstacles':<22} {'walls':<5}  description")
    for name, text in BUILTIN_SCENARIOS.items():
        s = make_scenario(name)
        kinds: dict[str, int] = {}
        for o in s.obstacles:
            kinds[type(o).__name__.lower()] = kinds.get(type(o).__name__.lower(), 0) + 1
        obstacles = ", ".join(f"{n} {k}" for k, n in kinds.items()) or "none"
        print(f"{name:<16} {s.n_agents:>4} {s.dim:>3} {obstacles:<22} "
              f"{'yes' if s.room is not None else 'no':<5}  {text}")
    return 0
