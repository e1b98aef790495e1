"""RL baselines (PPO, SAC; stable-baselines3) against the TSympOCNet planner, one evaluation.

For each scenario (default: single_obstacle with drag k = 1, and four_agents) this
plans with ``planners.pipeline.plan_scenario`` (TSympOCNet, optionally the PINN; without
and with a 5 mm safety margin on the drone radius, scored against the true one), trains
PPO and SAC with ``planners.rl.train.train_rl`` for a wall-time budget each, and flies every
method with the shared evaluation (``tsymp compare``'s ``compare_methods``): success
rate, collisions, control cost, terminal error, compute to obtain the policy and time
per step, without disturbance and with Gaussian action noise. Prints the tables and
writes ``benchmarks/results/rl_vs_planner.json`` (seeds, budgets and timesteps
recorded) and one bar chart per scenario and condition.

Run (the issue's budget is 30 minutes per agent; pass what the machine allows)::

    .venv/bin/python benchmarks/rl_vs_planner.py --budget-s 1800
    .venv/bin/python benchmarks/rl_vs_planner.py --budget-s 300 --reuse   # re-evaluate
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import asdict

from planners.evaluation.compare import compare_methods, markdown_table, write_comparison
from planners.evaluation.rollout import EvaluationConfig
from tsymp_env.builtins import make_scenario

SCENARIOS = {"single_obstacle": {"drag": 1.0}, "four_agents": {}}


def _plan(scenario, method: str, seed: int, margin: float, out: str, reuse: bool) -> dict:
    from planners.commands.plan import write_outputs
    from planners.pipeline import plan_scenario

    path = os.path.join(out, "plan.npz")
    if not (reuse and os.path.exists(path)):
        start = time.perf_counter()
        result = plan_scenario(scenario, method=method, seed=seed, margin=margin,
                               progress=False)
        write_outputs(result, out, gif=False)
        print(f"  planned {scenario.name} with {method} in {time.perf_counter() - start:.0f} s",
              flush=True)
    return {"method": method, "seed": seed, "margin": margin, "dir": out}


def _train(scenario, algo: str, seed: int, out: str, budget_s: float, timesteps: int,
           reuse: bool) -> dict:
    from planners.rl.train import train_rl

    if not (reuse and os.path.exists(os.path.join(out, "model.zip"))):
        run = train_rl(scenario, algo=algo, mode="shared", seed=seed, out_dir=out,
                       timesteps=timesteps, time_budget_s=budget_s, progress=False)
        print(f"  trained {algo} on {scenario.name}: {run['total_timesteps']} steps in "
              f"{run['training_seconds']:.0f} s", flush=True)
    with open(os.path.join(out, "run.json"), encoding="utf-8") as f:
        run = json.load(f)
    return {"algo": algo, "mode": run["mode"], "seed": run["seed"], "dir": out,
            "timesteps": run["total_timesteps"], "training_seconds": run["training_seconds"],
            "time_budget_s": run["segments"][-1]["time_budget_s"],
            "env_kwargs": run["env_kwargs"]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--algos", nargs="+", default=["ppo", "sac"], choices=["ppo", "sac"])
    parser.add_argument("--planners", nargs="*", default=["tsympocnet"],
                        choices=["tsympocnet", "pinn"], help="plan methods (default tsympocnet)")
    parser.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.005],
                        help="safety margins of the plans (default 0 and 5 mm)")
    parser.add_argument("--budget-s", type=float, default=1800.0,
                        help="wall-time budget per RL training run (default 1800)")
    parser.add_argument("--timesteps", type=int, default=50_000_000,
                        help="timestep cap per RL run (the budget usually stops it first)")
    parser.add_argument("--seed", type=int, default=0, help="seed of plans and RL runs")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.02],
                        help="action-noise levels of the evaluation (default 0 0.02)")
    parser.add_argument("--runs", default="runs/rl_vs_planner", help="plans and models go here")
    parser.add_argument("--out", default="benchmarks/results/rl_vs_planner.json")
    parser.add_argument("--reuse", action="store_true",
                        help="reuse plans and models already in --runs")
    args = parser.parse_args(argv)

    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    results = []
    for name in args.scenarios:
        scenario = make_scenario(name, **SCENARIOS[name])
        print(f"{name} (drag {scenario.drag}, {scenario.n_agents} drones)", flush=True)
        base = os.path.join(args.runs, name)
        plans = [_plan(scenario, m, args.seed, r,
                       os.path.join(base, m if r == 0 else f"{m}_margin{r:g}"), args.reuse)
                 for m in args.planners for r in args.margins]
        models = [_train(scenario, a, args.seed, os.path.join(base, a), args.budget_s,
                         args.timesteps, args.reuse) for a in args.algos]
        for sigma in args.noise:
            config = EvaluationConfig(episodes=args.episodes, seed=args.seed, action_noise=sigma)
            rows = compare_methods(scenario, plans=[p["dir"] for p in plans],
                                   models=[m["dir"] for m in models], config=config)
            title = (f"{name} (k = {scenario.drag}), {args.episodes} episodes, action noise "
                     f"{sigma}")
            paths = write_comparison(rows, os.path.join(base, f"noise_{sigma:g}"), title)
            print(f"\n{title}\n{markdown_table(rows)}\n  chart: {paths['png']}\n", flush=True)
            results.append({"scenario": name, "drag": scenario.drag, "action_noise": sigma,
                            "evaluation": asdict(config), "plans": plans, "models": models,
                            "rows": rows, "chart": paths["png"]})
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as f:
        json.dump({"benchmark": "rl_vs_planner", "started": started,
                   "command": " ".join([os.path.basename(sys.argv[0]), *(argv or sys.argv[1:])]),
                   "budget_s_per_rl_run": args.budget_s, "seed": args.seed,
                   "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
                   "results": results}, f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
