"""Plans as policies: replay, LQR tracking and re-planning, with and without disturbance.

For room_swap (M = 8) and the maze, flies each plan with the three policies of
:mod:`planners.policies` for seeded episodes, with no disturbance and with Gaussian
action noise plus a constant wind, and scores every episode with the shared
metrics (:mod:`planners.evaluation`, true drone radius). Prints a table and writes
``benchmarks/results/policies.json``. A replay-sampling comparison (average,
midpoint, start) on the same plans is included.

Plans: ``--plan-dir DIR`` reads ``DIR/<scenario>/plan.npz`` where present; any
missing plan is computed with ``--planner`` (``tsympocnet``: ``plan_scenario`` with
the ``--preset`` and ``--margin``; ``ipopt``: the CasADi/IPOPT baseline with the
margin) and saved under ``--out``.

Usage::

    python benchmarks/policies.py --planner ipopt            # 20 episodes
    python benchmarks/policies.py --plan-dir runs/plans       # saved plans
    python benchmarks/policies.py --quick                     # 2 episodes, room_swap only
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from typing import Any

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy
from planners.plan import Plan, load_plan, save_plan
from planners.policies.reference import SAMPLINGS
from planners.policies.replanners import REPLANNERS, make_replanner
from planners.policies.replanning import ReplanningPolicy
from planners.policies.replay import PlanReplayPolicy
from planners.policies.tracking import PlanTrackingPolicy
from planners.registry import make_planner
from tsymp_env.atomic_io import write_json
from tsymp_env.builtins import make_scenario
from tsymp_env.scenario import Scenario

SCENARIOS = {"room_swap_8": lambda: make_scenario("room_swap", n_agents=8),
             "maze": lambda: make_scenario("maze")}
RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "policies.json")


def get_plan(name: str, scenario: Scenario, args: argparse.Namespace) -> tuple[Plan, Any, str]:
    """(plan, network parameters or None, where it came from)."""
    if args.plan_dir:
        path = os.path.join(args.plan_dir, name, "plan.npz")
        if os.path.exists(path):
            return load_plan(path), None, path
    start = time.perf_counter()
    if args.planner == "ipopt":
        options = {"n_intervals": 100, "time_limit": args.plan_time_limit}
    else:
        from planners.tsympocnet.presets import preset

        config = preset(args.preset)
        options = {"config": config.scaled(0.05) if args.quick else config}
    plan, warm = make_planner(args.planner, margin=args.margin, **options).plan(scenario)
    params = warm if args.planner == "tsympocnet" else None  # the network's parameters
    path = os.path.join(args.out, "plans", name, "plan.npz")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    save_plan(plan, path)
    print(f"planned {name} with {args.planner} in {time.perf_counter() - start:.0f} s "
          f"(margin {args.margin}): planned min clearance "
          f"{plan.meta.metric('min_clearance')}", flush=True)
    return plan, params, path


def make_policy(kind: str, plan: Plan, params: Any, args: argparse.Namespace) -> Any:
    if kind == "replay":  # the stored rows: the plan's control sampled at each step's midpoint
        return PlanReplayPolicy(plan, feedforward="sampled")
    if kind == "replay-tracked":  # the default replay: controls discretised for the env
        return PlanReplayPolicy(plan)
    if kind == "track":
        return PlanTrackingPolicy(plan)
    planner, warm = make_replanner(args.replanner, plan, steps=args.replan_steps,
                                   params=params, n_intervals=args.replan_intervals,
                                   time_limit=args.replan_time_limit)
    return ReplanningPolicy(planner, plan=plan, warm_start=warm, every=args.every)


def sampling_study(scenario: Scenario, plan: Plan) -> dict[str, Any]:
    """Replay with each control sampling, no disturbance: error from the planned path."""
    out = {}
    for sampling in SAMPLINGS:
        policy = PlanReplayPolicy(plan, sampling=sampling, feedforward="sampled")
        report = evaluate_policy(policy, scenario, EvaluationConfig(episodes=1))
        e = report["episodes"][0]
        out[sampling] = {"terminal_error": e["terminal_error"],
                         "terminal_velocity_error": e["terminal_velocity_error"],
                         "min_clearance": e["min_clearance"]}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plan-dir", default=None, help="read DIR/<scenario>/plan.npz")
    parser.add_argument("--planner", choices=REPLANNERS, default="tsympocnet",
                        help="computes the plans missing from --plan-dir")
    parser.add_argument("--preset", default="fast", help="TSympOCNet preset")
    parser.add_argument("--margin", type=float, default=0.005,
                        help="safety margin added to the radius when planning (default 0.005)")
    parser.add_argument("--plan-time-limit", type=float, default=600.0,
                        help="IPOPT: seconds per plan")
    parser.add_argument("--scenarios", nargs="+", choices=sorted(SCENARIOS),
                        default=["room_swap_8", "maze"])
    parser.add_argument("--policies", nargs="+",
                        choices=("replay", "replay-tracked", "track", "replan"),
                        default=["replay", "track", "replan"])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--replan-episodes", type=int, default=None,
                        help="episodes for the re-planning policy (default --episodes)")
    parser.add_argument("--replanner", choices=REPLANNERS, default="ipopt",
                        help="planner of the re-planning policy (default ipopt: about 1 s "
                             "per re-plan here; tsympocnet takes tens of seconds on 2 CPUs)")
    parser.add_argument("--replan-steps", type=int, default=300,
                        help="TSympOCNet Adam steps per re-plan")
    parser.add_argument("--replan-intervals", type=int, default=50,
                        help="IPOPT shooting intervals per re-plan")
    parser.add_argument("--replan-time-limit", type=float, default=30.0,
                        help="IPOPT seconds per re-plan")
    parser.add_argument("--every", type=int, default=20, help="steps between re-plans")
    parser.add_argument("--action-noise", type=float, default=0.02)
    parser.add_argument("--wind", type=float, nargs=2, default=[0.01, -0.005])
    parser.add_argument("--goal-tolerance", type=float, default=0.02)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/benchmark_policies",
                        help="where computed plans are saved")
    parser.add_argument("--results", default=RESULTS, help="JSON output")
    parser.add_argument("--merge", action="store_true",
                        help="keep the other scenarios already in --results")
    parser.add_argument("--quick", action="store_true",
                        help="2 episodes, room_swap only, 5%% planner steps")
    args = parser.parse_args(argv)
    if args.quick:
        args.episodes, args.scenarios = 2, ["room_swap_8"]
    conditions = {"none": {}, "noise+wind": {"action_noise": args.action_noise,
                                              "wind": tuple(args.wind)}}
    rows, results = [], {"machine": platform.platform(), "python": sys.version.split()[0],
                         "command": " ".join(sys.argv),
                         "settings": {**vars(args), "results": os.path.relpath(args.results)},
                         "scenarios": {}}
    for name in args.scenarios:
        scenario = SCENARIOS[name]()
        plan, params, source = get_plan(name, scenario, args)
        entry: dict[str, Any] = {"plan": source, "plan_margin": plan.margin,
                                 "plan_planner": plan.meta.planner,
                                 "plan_metrics": plan.meta.metrics,
                                 "sampling": sampling_study(scenario, plan), "runs": {}}
        for condition, disturbance in conditions.items():
            for kind in args.policies:
                episodes = (args.replan_episodes or args.episodes) if kind == "replan" \
                    else args.episodes
                config = EvaluationConfig(episodes=episodes, seed=args.seed,
                                          goal_tolerance=args.goal_tolerance, **disturbance)
                start = time.perf_counter()
                report = evaluate_policy(make_policy(kind, plan, params, args), scenario,
                                         config)
                a = report["aggregate"]
                row = {"scenario": name, "condition": condition, "policy": kind,
                       "episodes": episodes, "success_rate": a["success_rate"],
                       "episodes_with_collision": a["episodes_with_collision"],
                       "collision_steps": a["collision_steps"]["mean"],
                       "min_clearance": a["min_clearance"]["min"],
                       "terminal_error": a["terminal_error"]["mean"],
                       "terminal_error_max": a["terminal_error"]["max"],
                       "cost": a["cost_control"]["mean"],
                       "policy_ms_per_step": 1e3 * a["policy_seconds_per_step"]["mean"],
                       "wall_s": time.perf_counter() - start}
                rows.append(row)
                entry["runs"][f"{condition}/{kind}"] = report
                _print_row(row, header=len(rows) == 1)
        results["scenarios"][name] = entry
        for sampling, values in entry["sampling"].items():
            print(f"  {name} replay sampling {sampling:<8}: terminal error "
                  f"{values['terminal_error']:.3g}, velocity error "
                  f"{values['terminal_velocity_error']:.3g}")
    results["table"] = rows
    if args.merge and os.path.exists(args.results):
        # Keep the other scenarios of an earlier run (each keeps its own settings).
        with open(args.results, encoding="utf-8") as f:
            old = json.load(f)
        kept = {k: v for k, v in old.get("scenarios", {}).items() if k not in args.scenarios}
        for entry in kept.values():
            entry.setdefault("settings", old.get("settings"))
        results["scenarios"] = {**kept, **results["scenarios"]}
        results["table"] = [r for r in old.get("table", []) if r["scenario"] in kept] + rows
    for name in args.scenarios:
        results["scenarios"][name]["settings"] = vars(args)
    os.makedirs(os.path.dirname(os.path.abspath(args.results)), exist_ok=True)
    write_json(args.results, results, default=float)
    print(f"wrote {args.results}")
    return 0


def _print_row(row: dict[str, Any], header: bool) -> None:
    if header:
        print(f"{'scenario':<12} {'condition':<11} {'policy':<7} {'eps':>3} {'success':>7} "
              f"{'coll.eps':>8} {'min clear':>10} {'term err':>9} {'max err':>9} "
              f"{'cost':>8} {'ms/step':>8}")
    print(f"{row['scenario']:<12} {row['condition']:<11} {row['policy']:<7} "
          f"{row['episodes']:>3} {row['success_rate']:>7.2f} {row['episodes_with_collision']:>8} "
          f"{row['min_clearance']:>10.4f} {row['terminal_error']:>9.2e} "
          f"{row['terminal_error_max']:>9.2e} {row['cost']:>8.4f} "
          f"{row['policy_ms_per_step']:>8.2f}", flush=True)


if __name__ == "__main__":
    sys.exit(main())
