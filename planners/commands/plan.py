"""``tsymp plan``: plan a scenario with a registered method, save plan.npz and metrics.json.

The ``--method`` choices are the names of :data:`planners.registry.PLANNERS`; each
command-line option goes to the methods whose options type has the field of that name,
and an option the chosen method does not take is refused. The default, ``auto``, chooses
the pipeline from what the scenario contains and escalates until a plan passes
verification (:mod:`planners.auto`). Every plan's verdict is in metrics.json.

Exit codes: 0 a verified plan; 2 bad usage or a missing extra; 3 (``EXIT_INFEASIBLE``)
no attempt gave a verified plan (the least infeasible is written, ``"feasible": false``);
4 (``EXIT_UNSOLVABLE``) the scenario is proven infeasible before training (nothing is
written).
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from planners.auto import DEFAULT_MARGIN, EXIT_INFEASIBLE, EXIT_UNSOLVABLE, InfeasibleScenarioError
from planners.commands import require_gif_writer
from planners.extras import require_extra
from planners.pipeline import DEFAULT_PRESET, PlanResult
from planners.plan import Plan, PlanMeta, save_plan
from planners.registry import PLANNERS, make_planner, option_names
from planners.tsympocnet.config import load_config
from planners.tsympocnet.presets import PRESETS, default_preset, preset
from planners.verdict import judge_plan
from tsymp_env.builtins import make_scenario
from tsymp_env.scenario import Scenario

__all__ = ["add_plan_arguments", "enable_compile_cache", "planner_options", "register", "run",
           "write_outputs"]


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
                        help="named hyper-parameters (default: chosen from what the scenario "
                             "contains, see planners.selection.choose_preset)")
    parser.add_argument("--config", metavar="FILE", default=None,
                        help="JSON or TOML file of config fields (on top of --preset)")
    parser.add_argument("--steps-scale", type=float, default=None, metavar="F",
                        help="multiply the Adam and L-BFGS steps by F (e.g. 0.05 for a quick run)")
    parser.add_argument("--margin", type=float, default=None, metavar="R",
                        help=f"safety margin added to the drones' radius in the constraints "
                             f"(default {DEFAULT_MARGIN:g} for --method auto, else 0; "
                             f"verification always uses the true radius)")
    parser.add_argument("--gif", action="store_true", help="also write DIR/plan.gif")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "plan", help="plan a scenario with TSympOCNet, the PINN or the IPOPT baseline",
        description="Plan a scenario with TSympOCNet (or the PINN, or IPOPT) and write "
                    "DIR/plan.npz and DIR/metrics.json (and DIR/plan.gif with --gif).")
    parser.add_argument("--scenario", required=True, metavar="NAME|FILE",
                        help="built-in scenario name (see `tsymp scenarios`) or JSON file")
    parser.add_argument("--agents", type=int, default=None, metavar="M",
                        help="number of drones (room_swap only)")
    parser.add_argument("--drag", type=float, default=None, metavar="K", help="drag coefficient")
    parser.add_argument("--method", choices=sorted(PLANNERS), default="auto",
                        help="; ".join(f"{name}: {spec.summary}" + (
                            f" (extra {spec.extra!r})" if spec.extra else "")
                            for name, spec in PLANNERS.items()))
    parser.add_argument("--time-limit", type=float, default=None, metavar="S",
                        help="wall-clock limit in seconds (auto: all attempts together; ipopt)")
    parser.add_argument("--out", default="runs/plan", metavar="DIR", help="output directory")
    parser.add_argument("--checkpoint", action="store_true",
                        help="write DIR/checkpoint.npz during training")
    parser.add_argument("--resume", action="store_true",
                        help="resume from DIR/checkpoint.npz (implies --checkpoint)")
    add_plan_arguments(parser)
    parser.set_defaults(func=run)


def build_config(args: argparse.Namespace, scenario: Scenario | None = None
                 ) -> tuple[Any, str | None]:
    """(config, preset name) from --preset, --config and --steps-scale.

    Without --preset and --config the preset is ``default_preset(scenario)``, chosen from
    what the scenario contains. With --config the name is None: the file may name its own
    preset or change any field, and the plan's meta holds the full config.
    """
    if args.preset or args.config or scenario is None:
        name = args.preset or DEFAULT_PRESET
    else:
        name = default_preset(scenario)
    config = preset(name)
    if args.config:
        config, name = load_config(args.config, base=config), None
    if args.steps_scale is not None:
        config = config.scaled(args.steps_scale)
    return config, name


def describe_config(name: str | None, args: argparse.Namespace) -> str:
    """"preset NAME" or "config FILE" for the summary line."""
    return f"preset {name}" if name is not None else f"config {args.config}"


def planner_options(args: argparse.Namespace, scenario: Scenario | None = None
                    ) -> tuple[dict[str, Any], str | None]:
    """The options of ``make_planner(args.method, ...)`` and the preset name, from `args`.

    Raises:
        ValueError: If an option was given that the method does not take.
    """
    accepted = set(option_names(args.method))
    given = {"--preset": args.preset, "--config": args.config,
             "--steps-scale": args.steps_scale, "--checkpoint": args.checkpoint or None,
             "--resume": args.resume or None, "--time-limit": args.time_limit}
    needs = {"--preset": "config", "--config": "config", "--steps-scale": "config",
             "--checkpoint": "checkpoint_dir", "--resume": "resume", "--time-limit": "time_limit"}
    refused = [flag for flag, value in given.items() if value is not None
               and needs[flag] not in accepted]
    if refused:
        raise ValueError(f"--method {args.method} does not take {', '.join(refused)}")
    margin = args.margin
    if margin is None:
        margin = DEFAULT_MARGIN if args.method == "auto" else 0.0
    options: dict[str, Any] = {"seed": args.seed, "margin": margin}
    name = None
    if "steps_scale" in accepted and not (args.preset or args.config):
        # auto: the preset is chosen per scenario (and per rung); scale every attempt
        options["steps_scale"] = args.steps_scale
    elif "config" in accepted:
        options["config"], name = build_config(args, scenario)
    if "progress" in accepted:
        options["progress"] = not args.no_progress
    if args.checkpoint or args.resume:
        options["checkpoint_dir"], options["resume"] = args.out, args.resume
    if args.time_limit is not None:
        options["time_limit"] = args.time_limit
    return options, name


def write_outputs(result: PlanResult | Plan, out: str, gif: bool) -> dict[str, str]:
    """Writes plan.npz, metrics.json (and plan.gif) of a plan or plan result; returns the paths."""
    plan = result.plan if isinstance(result, PlanResult) else result
    os.makedirs(out, exist_ok=True)
    paths = {"plan": os.path.join(out, "plan.npz"), "metrics": os.path.join(out, "metrics.json")}
    from planners.tsympocnet.network import TLSympNetParams

    params = result.params if isinstance(result, PlanResult) else None
    # A TSympOCNet's network travels with its plan (re-planners warm-start from it).
    save_plan(plan, paths["plan"], params=params if isinstance(params, TLSympNetParams) else None)
    with open(paths["metrics"], "w", encoding="utf-8") as f:
        json.dump(plan.meta.metrics, f, indent=1)
    if gif:
        from tsymp_env.render import save_trajectory_gif

        paths["gif"] = os.path.join(out, "plan.gif")
        save_trajectory_gif(plan.scenario, plan.times, plan.positions, paths["gif"])
    return paths


def print_metrics(meta: PlanMeta) -> None:
    """Prints the headline metrics of a plan (None where the planner does not record one)."""
    keys = ("cost", "cost_true", "cost_costate", "min_pair_clearance", "min_obstacle_clearance",
            "min_wall_clearance", "terminal_error", "hamiltonian_residual", "runtime_s",
            "iterations", "seed")
    for key in keys:
        value = meta.metric(key)
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key:<24} {text}")


def print_verdict(meta: PlanMeta) -> None:
    """Prints the attempts of the auto pipeline and the plan's verdict."""
    for i, attempt in enumerate(meta.metric("attempts") or (), 1):
        print(f"  attempt {i}: {attempt['rung']} ({attempt['method']}, margin "
              f"{1e3 * attempt['margin']:g} mm, {attempt['runtime_s']:.1f} s): "
              f"{attempt['verdict']}")
    verification = meta.metric("verification") or {}
    print(f"  {'verdict':<24} {verification.get('verdict', 'not verified')}")


def run(args: argparse.Namespace) -> int:
    if PLANNERS[args.method].extra:  # checked before any work, as --gif is
        require_extra(PLANNERS[args.method].extra, feature=f"--method {args.method}")
    if args.gif:
        require_gif_writer()
    enable_compile_cache()
    scenario = make_scenario(args.scenario, n_agents=args.agents, drag=args.drag)
    options, name = planner_options(args, scenario)
    try:
        plan, _ = make_planner(args.method, **options).plan(scenario)
    except InfeasibleScenarioError as err:
        print(f"tsymp plan: {scenario.name} has no feasible plan (proven before training):")
        for reason in err.reasons:
            print(f"  {reason.message}")
        return EXIT_UNSOLVABLE
    if plan.meta.metric("feasible") is None:  # a method without a verdict of its own
        plan = judge_plan(plan, scenario).plan
    if name is not None or args.config:
        plan = plan._replace(meta=plan.meta.replace(preset=name))
        how = f", {describe_config(name, args)}"
    else:
        how = f", preset {plan.meta.preset}" if plan.meta.preset else ""
    paths = write_outputs(plan, args.out, args.gif)
    print(f"planned {scenario.name} ({scenario.n_agents} drones) with {args.method}{how}:")
    print_metrics(plan.meta)
    print_verdict(plan.meta)
    for path in paths.values():
        print(f"wrote {path}")
    if not plan.meta.metric("feasible"):
        print(f"tsymp plan: no verified plan for {scenario.name}; the least infeasible one "
              f"is written with \"feasible\": false (exit {EXIT_INFEASIBLE})")
        return EXIT_INFEASIBLE
    return 0
