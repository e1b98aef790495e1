"""A world that changes: replay, tracking and re-planning under events (issue #14).

For room_swap M = 8, M = 16 and the maze, three cases each, built from the first plan:

- ``obstacle``: a circle (radius 0.05) appears at t = T/3 on the planned paths (on one
  drone's planned position at t = 0.55 T, the first drone for which it touches no drone
  at T/3 and no goal);
- ``goals``: at t = T/2 two drones swap their goals (two ``set_goal`` events);
- ``failure``: at t = T/3 the drone on the busiest crossing (the most drones within
  0.2 m of its planned position over [T/3, 2T/3]) is disabled.

Each case is flown for seeded episodes with action noise 0.02 by PlanReplayPolicy,
PlanTrackingPolicy, ReplanningPolicy with the TSympOCNet re-planner (one compiled
program, warm-started from the first plan's network, ``latency="measured"``: the
drones fly the previous plan until the re-plan is ready; ``--latency S`` fixes the
latency at S seconds instead, so that a lever can be compared on any machine) and with
IPOPT (warm-started, extra ``ipopt``), and a PPO model with ``--ppo DIR``. Columns: success rate,
episodes with a collision, cost, terminal error, and the wall-clock latency of the
re-plans (p50 / p95 / max) against the simulated time between re-plans. Prints a table
and writes ``benchmarks/results/events.json``.

First plans: TSympOCNet (``plan_scenario``, the scenario's default preset, margin
``--margin``) with its network parameters, saved as ``<--plan-dir>/<scenario>/plan.npz``
and read from there when present. Every policy flies the first plan's checked positions:
``--reference spline`` (default) takes its velocities and controls from the spline through
them (``planners.policies.reference.spline_plan``), as every re-plan's are; ``plan``
flies the network's own velocities and controls, which disagree with its positions where
training stopped short (the maze's ``kinematic_error`` 0.049).

Usage::

    python benchmarks/events.py                         # every scenario and case, 20 episodes
    python benchmarks/events.py --quick                 # room_swap M = 8, obstacle, 2 episodes
    python benchmarks/events.py --ppo runs/ppo_events   # PPO rows (SB3 runs, per scenario)
    python benchmarks/events.py --detour --followups 1  # re-planning with both levers

``--detour`` gives the re-planning policies a :class:`planners.policies.RouteDetour` (grid
routes for the drones a pop-up obstacle blocks); ``--followups N`` starts N more re-plans
as soon as an event's re-plan flies.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time
from typing import Any

import numpy as np

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy
from planners.plan import Plan, load_plan, load_plan_params, save_plan
from planners.policies.detour import RouteDetour
from planners.policies.reference import spline_plan
from planners.policies.replanners import (
    REPLAN_LATENCY_BUDGET,
    make_replanner,
    parse_latency_budget,
)
from planners.policies.replanning import REFINE_BELOW, ReplanningPolicy
from planners.policies.replay import PlanReplayPolicy
from planners.policies.tracking import PlanTrackingPolicy
from tsymp_env.atomic_io import write_json
from tsymp_env.builtins import make_scenario
from tsymp_env.events import AddObstacle, Disable, SetGoal
from tsymp_env.scenario import Circle, Scenario

SCENARIOS = {"room_swap_8": lambda: make_scenario("room_swap", n_agents=8),
             "room_swap_16": lambda: make_scenario("room_swap", n_agents=16),
             "maze": lambda: make_scenario("maze"),
             "room_swap_64": lambda: make_scenario("room_swap", n_agents=64)}
#: What runs without --scenarios (room_swap_64 only on request: its first plan takes minutes).
DEFAULT_SCENARIOS = ("room_swap_8", "room_swap_16", "maze")
CASES = ("obstacle", "goals", "failure")
POLICIES = ("replay", "track", "replan-tsympocnet", "replan-ipopt")
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "events.json")


def first_plan(name: str, scenario: Scenario, args: argparse.Namespace) -> tuple[Plan, Any]:
    """The first TSympOCNet plan and its network parameters (cached under --plan-dir)."""
    path = os.path.join(args.plan_dir, name, "plan.npz")
    if os.path.exists(path):
        params = load_plan_params(path)
        if params is not None:
            return load_plan(path), params
    from planners.pipeline import plan_scenario
    from planners.tsympocnet.presets import default_preset, preset

    config = preset(default_preset(scenario))
    if args.quick:
        config = config.scaled(0.2)
    start = time.perf_counter()
    result = plan_scenario(scenario, config=config, margin=args.margin, fly=False)
    print(f"  first plan of {name}: {time.perf_counter() - start:.0f} s, cost "
          f"{result.plan.meta.metric('cost'):.4f}, feasible {result.plan.meta.metric('feasible')}",
          flush=True)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    save_plan(result.plan, path, params=result.params)
    return result.plan, result.params


def _at(plan: Plan, t: float) -> np.ndarray:
    return plan.positions[int(np.argmin(np.abs(plan.times - t)))]


def case_events(case: str, plan: Plan, scenario: Scenario) -> tuple[Any, ...]:
    """The events of `case` for the first `plan` (see the module docstring)."""
    T, r = scenario.horizon, scenario.radius
    if case == "obstacle":
        radius, now = 0.05, _at(plan, T / 3)
        for i in range(scenario.n_agents):
            center = _at(plan, 0.55 * T)[i]
            near = np.concatenate([now, scenario.goals])
            if np.linalg.norm(near - center, axis=-1).min() > radius + r + 0.01:
                return (AddObstacle(time=T / 3, obstacle=Circle(center=center, radius=radius)),)
        raise ValueError(f"no free spot for the obstacle on the paths of {scenario.name}")
    if case == "goals":
        g = scenario.goals
        return (SetGoal(time=T / 2, agent=0, goal=g[1]), SetGoal(time=T / 2, agent=1, goal=g[0]))
    window = plan.positions[(plan.times >= T / 3) & (plan.times <= 2 * T / 3)]
    dist = np.linalg.norm(window[:, :, None] - window[:, None, :], axis=-1)
    busiest = int(np.argmax((dist < 0.2).sum(axis=(0, 2))))
    return (Disable(time=T / 3, agent=busiest),)


def _ppo_run(scenario: Scenario, run_dirs: list[str]) -> Any:
    """The SB3 policy of the first of `run_dirs` trained on `scenario` (None: none was)."""
    from planners.rl.policy import load_policy

    for run_dir in run_dirs:
        policy = load_policy(run_dir)
        if policy.scenario.to_dict() == scenario.to_dict():
            return policy
    return None


def make_policy(kind: str, plan: Plan, params: Any, args: argparse.Namespace) -> Any:
    if kind == "replay":
        return PlanReplayPolicy(plan)
    if kind == "track":
        return PlanTrackingPolicy(plan)
    if kind == "ppo":
        return _ppo_run(plan.scenario, args.ppo)
    method = kind.split("-", 1)[1]
    planner, warm = make_replanner(method, plan, steps=args.replan_steps, params=params,
                                   n_intervals=args.replan_intervals,
                                   time_limit=args.replan_time_limit, margin=args.replan_margin,
                                   latency_budget=args.replan_latency_budget)
    return ReplanningPolicy(planner, plan=plan, warm_start=warm, every=args.every,
                            latency=args.latency, followups=args.followups,
                            refine_below=args.refine_below,
                            detour=RouteDetour() if args.detour else None)


def _row(kind: str, report: dict[str, Any], policy: Any, dt: float,
         every: int) -> dict[str, Any]:
    a = report["aggregate"]
    row = {"policy": kind, "episodes": a["episodes"], "success_rate": a["success_rate"],
           "episodes_with_collision": a["episodes_with_collision"],
           "cost": a["cost"]["mean"], "terminal_error": a["terminal_error"]["mean"],
           "terminal_error_max": a["terminal_error"]["max"]}
    log = getattr(policy, "latency_log", None)
    if log:
        lat = np.array([e["latency"] for e in log])
        wall = np.array([e["seconds"] for e in log])  # differs from lat with --latency S
        row.update(replans=len(lat), latency_p50=float(np.percentile(lat, 50)),
                   latency_p95=float(np.percentile(lat, 95)), latency_max=float(lat.max()),
                   seconds_p50=float(np.percentile(wall, 50)),
                   seconds_p95=float(np.percentile(wall, 95)), seconds_max=float(wall.max()),
                   event_replans=int(sum(e["event"] for e in log)),
                   steps_per_replan=getattr(getattr(policy, "planner", None), "steps", None),
                   replan_budget_s=every * dt, replan_failures=sum(
                       e.get("policy_replan_failures", 0) for e in report["episodes"]),
                   detours=sum(e.get("policy_detours", 0) for e in report["episodes"]),
                   thin=sum(e.get("policy_replan_thin", 0) for e in report["episodes"]))
    return row


def _fmt(row: dict[str, Any]) -> str:
    lat = (f"{row['latency_p50']:.3f} / {row['latency_p95']:.3f} / {row['latency_max']:.3f}"
           if "latency_p50" in row else "-")
    return (f"| {row['scenario']} | {row['case']} | {row['policy']} | {row['episodes']} | "
            f"{row['success_rate']:.2f} | {row['episodes_with_collision']} | {row['cost']:.4f} | "
            f"{row['terminal_error']:.2e} | {lat} |")


def _refine_below(text: str) -> float | None:
    """--refine-below: metres, or "none"."""
    if text.lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be metres or 'none', got {text!r}")
    return value


def _latency(text: str) -> str | float:
    """--latency: "measured" or seconds >= 0."""
    if text == "measured":
        return text
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not (value >= 0.0 and np.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be 'measured' or seconds >= 0, got {text!r}")
    return value


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true",
                   help="room_swap M = 8, obstacle case, 2 episodes, a short first plan")
    p.add_argument("--scenarios", nargs="*", default=None, choices=sorted(SCENARIOS))
    p.add_argument("--cases", nargs="*", default=None, choices=CASES)
    p.add_argument("--policies", nargs="*", default=None, choices=POLICIES)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--action-noise", type=float, default=0.02)
    p.add_argument("--margin", type=float, default=0.005, help="margin of the first plans")
    p.add_argument("--every", type=int, default=20, help="steps between scheduled re-plans")
    p.add_argument("--replan-margin", type=float, default=None,
                   help="margin of the re-plans' constraints (default: the larger of the "
                        "first plan's and REPLAN_MARGIN)")
    p.add_argument("--replan-steps", type=int, default=None,
                   help="TSympOCNet: Adam steps per re-plan (default REPLAN_STEPS)")
    p.add_argument("--replan-latency-budget", type=parse_latency_budget,
                   default=REPLAN_LATENCY_BUDGET, metavar="S|none",
                   help="TSympOCNet: run as many of the --replan-steps as fit in S seconds, "
                        f"timed on this machine (default {REPLAN_LATENCY_BUDGET}); none: all")
    p.add_argument("--replan-intervals", type=int, default=50, help="IPOPT: shooting intervals")
    p.add_argument("--replan-time-limit", type=float, default=30.0, help="IPOPT: seconds")
    p.add_argument("--latency", type=_latency, default="measured",
                   help="'measured' (default: the drones fly the previous plan for the "
                        "re-plan's wall-clock time) or a fixed latency in seconds, which makes "
                        "the flights independent of the machine's speed and load")
    p.add_argument("--reference", choices=("spline", "plan"), default="spline",
                   help="what the policies fly of the first plan: the spline through its "
                        "positions (default) or its own velocities and controls")
    p.add_argument("--followups", type=int, default=0,
                   help="re-plans started right after an event's re-plan flies (default 0)")
    p.add_argument("--refine-below", type=_refine_below, default=REFINE_BELOW,
                   metavar="M|none",
                   help="a re-plan flown with a planned clearance below M metres is refined "
                        f"at once (ReplanningPolicy(refine_below=...); default {REFINE_BELOW})")
    p.add_argument("--detour", action="store_true",
                   help="re-planning policies fall back on grid-route detours for the drones "
                        "an obstacle blocks (planners.policies.RouteDetour)")
    p.add_argument("--ppo", nargs="+", default=None, metavar="DIR",
                   help="SB3 PPO run directories: adds a PPO row to each scenario one of "
                        "them was trained on")
    p.add_argument("--plan-dir", default=os.path.join("runs", "events", "plans"))
    p.add_argument("--out", default=RESULTS)
    args = p.parse_args(argv)
    if args.replan_steps is None:
        from planners.policies.replanners import REPLAN_STEPS

        args.replan_steps = REPLAN_STEPS
    names = args.scenarios or (["room_swap_8"] if args.quick else list(DEFAULT_SCENARIOS))
    cases = args.cases or (["obstacle"] if args.quick else list(CASES))
    kinds = list(args.policies or POLICIES) + (["ppo"] if args.ppo else [])
    episodes = 2 if args.quick else args.episodes
    rows: list[dict[str, Any]] = []
    header = ("| scenario | case | policy | episodes | success | collided | cost | "
              "terminal error | re-plan latency p50 / p95 / max (s) |")
    print(header + "\n|" + "---|" * 9, flush=True)
    for name in names:
        scenario = SCENARIOS[name]()
        plan, params = first_plan(name, scenario, args)
        if args.reference == "spline":
            plan = spline_plan(plan)
        for case in cases:
            events = case_events(case, plan, scenario)
            config = EvaluationConfig(episodes=episodes, action_noise=args.action_noise,
                                      events=events)
            for kind in kinds:
                if kind == "replan-ipopt":
                    from planners.extras import MissingExtraError, require_extra
                    from planners.registry import PLANNERS

                    try:
                        require_extra(PLANNERS["ipopt"].extra, feature="the IPOPT re-planner")
                    except MissingExtraError as err:
                        print(f"| {name} | {case} | {kind} | skipped: {err}")
                        continue
                policy = make_policy(kind, plan, params, args)
                if policy is None:
                    print(f"| {name} | {case} | {kind} | skipped: no --ppo run trained on "
                          f"{name}")
                    continue
                view = "gym" if kind == "ppo" else "parallel"
                start = time.perf_counter()
                report = evaluate_policy(policy, scenario, dataclasses.replace(config, view=view))
                row = {"scenario": name, "case": case,
                       "events": [e.to_dict() for e in events],
                       **_row(kind, report, policy, report["config"]["dt"] or
                              scenario.horizon / 200, args.every),
                       "seconds": time.perf_counter() - start}
                rows.append(row)
                print(_fmt(row), flush=True)
                write_json(args.out, {"machine": platform.platform(),
                                      "python": sys.version.split()[0], "quick": args.quick,
                                      "episodes": episodes, "action_noise": args.action_noise,
                                      "every": args.every, "replan_steps": args.replan_steps,
                                      "latency": args.latency,
                                      "replan_latency_budget": args.replan_latency_budget,
                                      "replan_margin": args.replan_margin,
                                      "reference": args.reference, "detour": args.detour,
                                      "followups": args.followups,
                                      "refine_below": args.refine_below,
                                      "rows": rows})
    print(f"wrote {os.path.relpath(args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
