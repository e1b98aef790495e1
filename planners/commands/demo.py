"""``tsymp demo``: plan room_swap with 8 drones (default preset), print metrics, write a GIF."""

from __future__ import annotations

import argparse

from planners.commands import require_gif_writer
from planners.commands.plan import (
    add_plan_arguments,
    build_config,
    describe_config,
    enable_compile_cache,
    print_metrics,
    print_verdict,
    write_outputs,
)
from planners.registry import make_planner
from tsymp_env.builtins import make_scenario

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "demo", help="plan room_swap with 8 drones and write the GIF",
        description="Plan the room swap with M = 8 drones on the default preset, print the "
                    "metrics and write DIR/plan.npz, DIR/metrics.json and DIR/plan.gif.")
    parser.add_argument("--out", default="runs/demo", metavar="DIR", help="output directory")
    parser.add_argument("--agents", type=int, default=8, metavar="M", help="number of drones")
    add_plan_arguments(parser)
    parser.set_defaults(func=run, gif=True)


def run(args: argparse.Namespace) -> int:
    require_gif_writer()
    enable_compile_cache()
    scenario = make_scenario("room_swap", n_agents=args.agents)
    config, name = build_config(args)
    margin = 0.0 if args.margin is None else args.margin  # the published-style default row
    planner = make_planner("tsympocnet", config=config, seed=args.seed, margin=margin,
                           progress=not args.no_progress)
    plan, _ = planner.plan(scenario)
    plan = plan._replace(meta=plan.meta.replace(preset=name))
    paths = write_outputs(plan, args.out, gif=True)
    print(f"demo: room_swap with {scenario.n_agents} drones, {describe_config(name, args)}:")
    print_metrics(plan.meta)
    print_verdict(plan.meta)
    for path in paths.values():
        print(f"wrote {path}")
    return 0
