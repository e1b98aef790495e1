"""``tsymp plan``: plan a scenario with TSympOCNet (or the PINN), save plan.npz and metrics.json."""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from planners.pipeline import DEFAULT_PRESET, METHODS, PlanResult, plan_scenario
from planners.plan import save_plan
from planners.tsympocnet.config import load_config
from planners.tsympocnet.presets import LARGE_SWARM, PRESETS, default_preset, preset
from tsymp_env.builtins import make_scenario

__all__ = ["add_plan_arguments", "enable_compile_cache", "register", "run", "write_outputs"]


def enable_compile_cache() -> None:
    """Turns on JAX's persistent compilation cache for the command line.

    Compiling the training program takes a large share of a short run on a CPU; the
    cache makes a repeated ``tsymp plan``/``tsymp demo`` skip it. The directory is
    ``$TSYMP_JAX_CACHE`` (set it to ``0`` to disable), default ``~/.cache/tsymp/jax``.
    """
    path = os.environ.get("TSYMP_JAX_CACHE", os.path.join("~", ".cache", "tsymp", "jax"))
    if path in ("", "0"):
        return
    import jax

    jax.config.update("jax_compilation_cache_dir", os.path.expanduser(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def add_plan_arguments(parser: argparse.ArgumentParser) -> None:
    """The options shared by ``tsymp plan`` and ``tsymp demo``."""
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None,
                        help=f"named hyper-parameters (default {DEFAULT_PRESET!r}; "
                             f"{default_preset('maze')!r} for the maze, "
                             f"{default_preset('swarm3d')!r} for the 3-D swarm, "
                             f"{default_preset('room_swap', LARGE_SWARM)!r} for "
                             f"{LARGE_SWARM} drones or more)")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="JSON or TOML file of config fields (on top of --preset)")
    parser.add_argument("--steps-scale", type=float, default=None, metavar="F",
                        help="multiply the Adam and L-BFGS steps by F (e.g. 0.05 for a quick run)")
    parser.add_argument("--margin", type=float, default=0.0, metavar="R",
                        help="safety margin added to the drones' radius in the constraints")
    parser.add_argument("--gif", action="store_true", help="also write DIR/plan.gif")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "plan", help="plan a scenario with TSympOCNet or the PINN baseline",
        description="Train TSympOCNet (or the PINN) on a scenario and write DIR/plan.npz and "
                    "DIR/metrics.json (and DIR/plan.gif with --gif).")
    parser.add_argument("--scenario", required=True, metavar="NAME|FILE",
                        help="built-in scenario name (see `tsymp scenarios`) or JSON file")
    parser.add_argument("--agents", type=int, default=None, metavar="M",
                        help="number of drones (room_swap only)")
    parser.add_argument("--drag", type=float, default=None, metavar="K", help="drag coefficient")
    parser.add_argument("--method", choices=sorted(METHODS), default="tsympocnet")
    parser.add_argument("--out", default="runs/plan", metavar="DIR", help="output directory")
    parser.add_argument("--checkpoint", action="store_true",
                        help="write DIR/checkpoint.npz during training")
    parser.add_argument("--resume", action="store_true",
                        help="resume from DIR/checkpoint.npz (implies --checkpoint)")
    add_plan_arguments(parser)
    parser.set_defaults(func=run)


def build_config(args: argparse.Namespace, scenario_name: str | None = None,
                 n_agents: int | None = None) -> tuple[Any, str | None]:
    """(config, preset name) from --preset, --config and --steps-scale.

    Without --preset and --config the preset is ``default_preset(scenario_name, n_agents)``.
    With --config the name is None: the file may name its own preset or change any field,
    and the plan's meta holds the full config.
    """
    if args.preset or args.config or scenario_name is None:
        name = args.preset or DEFAULT_PRESET
    else:
        name = default_preset(scenario_name, n_agents)
    config = preset(name)
    if args.config:
        config, name = load_config(args.config, base=config), None
    if args.steps_scale is not None:
        config = config.scaled(args.steps_scale)
    return config, name


def describe_config(name: str | None, args: argparse.Namespace) -> str:
    """"preset NAME" or "config FILE" for the summary line."""
    return f"preset {name}" if name is not None else f"config {args.config}"


def write_outputs(result: PlanResult, out: str, gif: bool) -> dict[str, str]:
    """Writes plan.npz, metrics.json (and plan.gif); returns the paths."""
    os.makedirs(out, exist_ok=True)
    paths = {"plan": os.path.join(out, "plan.npz"), "metrics": os.path.join(out, "metrics.json")}
    save_plan(result.plan, paths["plan"])
    with open(paths["metrics"], "w", encoding="utf-8") as f:
        json.dump(result.plan.meta["metrics"], f, indent=1)
    if gif:
        from tsymp_env.render import save_trajectory_gif

        paths["gif"] = os.path.join(out, "plan.gif")
        plan = result.plan
        save_trajectory_gif(plan.scenario, plan.times, plan.positions, paths["gif"])
    return paths


def print_metrics(metrics: dict[str, Any]) -> None:
    keys = ("cost", "cost_true", "cost_costate", "min_pair_clearance", "min_obstacle_clearance",
            "min_wall_clearance", "terminal_error", "hamiltonian_residual", "runtime_s",
            "iterations", "seed")
    for key in keys:
        value = metrics.get(key)
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key:<24} {text}")


def run(args: argparse.Namespace) -> int:
    enable_compile_cache()
    scenario = make_scenario(args.scenario, n_agents=args.agents, drag=args.drag)
    config, name = build_config(args, scenario.name, scenario.n_agents)
    result = plan_scenario(scenario, method=args.method, config=config, seed=args.seed,
                           margin=args.margin, progress=not args.no_progress,
                           checkpoint_dir=args.out if (args.checkpoint or args.resume) else None,
                           resume=args.resume)
    result.plan.meta["preset"] = name
    paths = write_outputs(result, args.out, args.gif)
    print(f"planned {scenario.name} ({scenario.n_agents} drones) with {args.method}, "
          f"{describe_config(name, args)}:")
    print_metrics(result.plan.meta["metrics"])
    for path in paths.values():
        print(f"wrote {path}")
    return 0
