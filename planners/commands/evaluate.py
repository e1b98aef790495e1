"""``tsymp evaluate``: fly a policy in the environment for seeded episodes and score it.

Policies are built by the functions in :data:`POLICY_BUILDERS`, keyed by the
``--policy`` name. Extension point: a new kind of policy (for example an SB3 model
given with ``--model DIR``) adds its options in :func:`register` and a builder
``(args, plan, scenario) -> (policy, view)`` here; the evaluation itself
(:func:`planners.evaluation.evaluate_policy`) is the same for all of them.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Callable
from typing import Any

from planners.commands import require_gif_writer
from planners.evaluation.rollout import EvaluationConfig, evaluate_policy, write_evaluation
from planners.extras import require_extra
from planners.plan import Plan, load_plan
from planners.policies.replanners import (
    REPLAN_LATENCY_BUDGET,
    REPLAN_STEPS,
    REPLANNERS,
    parse_latency_budget,
)
from planners.registry import PLANNERS
from tsymp_env.events import load_events
from tsymp_env.scenario import Scenario

__all__ = ["POLICY_BUILDERS", "register", "run"]


def _wind(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"--wind must be comma-separated numbers such as "
                                         f"0.01,-0.005, got {text!r}") from err
    if len(values) not in (2, 3):
        raise argparse.ArgumentTypeError(f"--wind must have 2 or 3 components, got {text!r}")
    return values


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "evaluate", help="fly a plan (replay, LQR tracking or re-planning) in the environment",
        description="Roll a policy out in DroneSwarmEnv for seeded episodes with optional "
                    "disturbances and write evaluation.json (per-episode and mean/std "
                    "metrics, scored against the true drone radius).")
    parser.add_argument("--plan", default=None, metavar="PLAN",
                        help="plan.npz, or a directory holding one")
    parser.add_argument("--model", default=None, metavar="DIR",
                        help="instead of --plan: an SB3 run directory of `tsymp train-rl`, "
                             "flown through predict() on the Gymnasium view")
    parser.add_argument("--policy", choices=sorted(POLICY_BUILDERS), default="track",
                        help="replay: open loop; track: time-varying LQR around the plan; "
                             "replan: re-solve with TSympOCNet every --every steps "
                             "(default track)")
    parser.add_argument("--reference", choices=("plan", "spline"), default="plan",
                        help="track: follow the plan's own states (default) or the spline "
                             "through its positions (for a plan whose velocities are not the "
                             "rate of its positions)")
    parser.add_argument("--episodes", type=int, default=20, help="seeded episodes (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed S + i")
    parser.add_argument("--action-noise", type=float, default=0.0, metavar="SIGMA",
                        help="std of Gaussian noise on each acceleration component per step")
    parser.add_argument("--wind", type=_wind, default=None, metavar="VX,VY",
                        help="constant wind acceleration, e.g. 0.01,-0.005")
    parser.add_argument("--start-jitter", type=float, default=0.0, metavar="R",
                        help="start positions perturbed uniformly within radius R")
    parser.add_argument("--goal-tolerance", type=float, default=0.02, metavar="D",
                        help="success: every drone within D of its goal at T, no collision "
                             "(default 0.02)")
    parser.add_argument("--view", choices=("parallel", "gym"), default="parallel",
                        help="call the policy on the ParallelEnv dict or through predict() "
                             "on the Gymnasium view (default parallel)")
    parser.add_argument("--every", type=int, default=20,
                        help="replan: steps between re-plans (default 20)")
    parser.add_argument("--error-threshold", type=float, default=None,
                        help="replan: also re-plan when the position error exceeds this")
    parser.add_argument("--replanner", choices=REPLANNERS, default="tsympocnet",
                        help="replan: TSympOCNet with a small step budget, warm-started from "
                             "the network parameters plan.npz carries (else cold) or the "
                             "IPOPT baseline warm-started from the plan (default tsympocnet)")
    parser.add_argument("--replan-steps", type=int, default=REPLAN_STEPS,
                        help=f"replan: TSympOCNet Adam steps per re-plan, the most under "
                             f"--replan-latency-budget (default {REPLAN_STEPS})")
    parser.add_argument("--replan-latency-budget", type=parse_latency_budget,
                        default=REPLAN_LATENCY_BUDGET, metavar="S|none",
                        help=f"replan: TSympOCNet runs as many of its steps as fit in S "
                             f"seconds, timed on this machine (default "
                             f"{REPLAN_LATENCY_BUDGET}); none: all of them")
    parser.add_argument("--followups", type=int, default=0, metavar="N",
                        help="replan: N more re-plans right after an event's re-plan flies, "
                             "each refining the last (default 0)")
    parser.add_argument("--detour", action="store_true",
                        help="replan: where a re-plan would collide, reroute the drones whose "
                             "path an obstacle now blocks on a grid of the free space "
                             "(planners.policies.RouteDetour; needs room walls)")
    parser.add_argument("--events", default=None, metavar="FILE.json",
                        help="a JSON list of events (obstacles appearing, goal changes, "
                             "failures) added to the scenario's own; the scoring uses the "
                             "world as it was at each step")
    parser.add_argument("--gif", default=None, metavar="OUT.gif",
                        help="write the first episode as an animated GIF")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="directory of evaluation.json (default: the plan's directory)")
    parser.set_defaults(func=run)


def _plan_path(text: str) -> str:
    path = os.path.join(text, "plan.npz") if os.path.isdir(text) else text
    if not os.path.exists(path):
        raise FileNotFoundError(f"--plan: no plan file at {path!r}; give plan.npz or a "
                                f"directory written by `tsymp plan`")
    return path


def _replay(args: argparse.Namespace, plan: Plan, scenario: Scenario) -> Any:
    from planners.policies.replay import PlanReplayPolicy

    return PlanReplayPolicy(plan)


def _track(args: argparse.Namespace, plan: Plan, scenario: Scenario) -> Any:
    from planners.policies.tracking import PlanTrackingPolicy

    return PlanTrackingPolicy(plan, reference=args.reference)


def _replan(args: argparse.Namespace, plan: Plan, scenario: Scenario) -> Any:
    from planners.plan import load_plan_params
    from planners.policies.detour import RouteDetour
    from planners.policies.replanners import make_replanner
    from planners.policies.replanning import ReplanningPolicy

    params = load_plan_params(args.plan) if args.replanner == "tsympocnet" else None
    planner, warm_start = make_replanner(args.replanner, plan, steps=args.replan_steps,
                                         params=params,
                                         latency_budget=args.replan_latency_budget)
    return ReplanningPolicy(planner, plan=plan, warm_start=warm_start, every=args.every,
                            error_threshold=args.error_threshold, followups=args.followups,
                            detour=RouteDetour() if args.detour else None)


#: ``--policy`` name -> builder ``(args, plan, scenario) -> policy``.
POLICY_BUILDERS: dict[str, Callable[[argparse.Namespace, Plan, Scenario], Any]] = {
    "replay": _replay,
    "track": _track,
    "replan": _replan,
}


def run(args: argparse.Namespace) -> int:
    if (args.plan is None) == (args.model is None):
        raise ValueError("give exactly one of --plan PLAN or --model DIR")
    if args.model is not None:
        from planners.rl.policy import require_run_extra  # SB3 or RLlib, from run.json

        require_run_extra(args.model)
    elif args.policy == "replan" and PLANNERS[args.replanner].extra:
        require_extra(PLANNERS[args.replanner].extra, feature=f"--replanner {args.replanner}")
    if args.gif:
        require_gif_writer()
    if args.model is not None:  # an SB3 run: same evaluation, through predict()
        from planners.rl.policy import load_policy

        policy = load_policy(args.model)
        scenario, args.view, args.policy = policy.scenario, "gym", f"{policy.algo}-{policy.mode}"
        source = {"model": os.path.relpath(args.model)}
    else:
        args.plan = _plan_path(args.plan)
        plan = load_plan(args.plan)
        scenario = plan.scenario
        source = {"plan": os.path.relpath(args.plan), "plan_margin": plan.margin}
        if args.policy == "track":
            source["reference"] = args.reference
    config = EvaluationConfig(episodes=args.episodes, seed=args.seed,
                              action_noise=args.action_noise, wind=args.wind,
                              start_jitter=args.start_jitter, goal_tolerance=args.goal_tolerance,
                              view=args.view,
                              events=load_events(args.events) if args.events else ())
    if args.wind is not None and len(args.wind) != scenario.dim:
        raise ValueError(f"--wind must have {scenario.dim} components for the {scenario.dim}-D "
                         f"scenario {scenario.name!r}, got {len(args.wind)}")
    if args.model is None:
        policy = POLICY_BUILDERS[args.policy](args, plan, scenario)
    report = evaluate_policy(policy, scenario, config, gif=args.gif)
    out = args.out or (args.model or os.path.dirname(os.path.abspath(args.plan)))
    path = write_evaluation(report, out, policy=args.policy, **source)
    a = report["aggregate"]
    print(f"{args.policy} on {scenario.name}: {config.episodes} episode(s), action noise "
          f"{config.action_noise}, wind {config.wind}, start jitter {config.start_jitter}"
          + (f", {len(config.events)} event(s) from {args.events}" if config.events else ""))
    print(f"  success rate        {a['success_rate']:.2f}  (tolerance {config.goal_tolerance})")
    for key, label in (("terminal_error", "terminal error"), ("cost_control", "control cost"),
                       ("min_clearance", "min clearance"), ("collision_steps", "collisions"),
                       ("policy_seconds_per_step", "policy s/step")):
        if key in a:
            print(f"  {label:<19} {a[key]['mean']:.4g} +/- {a[key]['std']:.2g}")
    if args.gif:
        print(f"  wrote {args.gif}")
    print(f"  wrote {path}")
    return 0
