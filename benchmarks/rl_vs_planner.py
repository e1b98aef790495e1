"""RL (PPO, SAC; stable-baselines3 and RLlib) against the planners, one evaluation.

For each scenario (default: single_obstacle with drag k = 1, four_agents, room_swap with
M = 8 and M = 16, and the maze) this plans with ``tsymp plan`` (TSympOCNet, flown as the
LQR-tracked plan, and the IPOPT baseline), trains each RL method of ``--rl`` for a
wall-time budget with the same reward settings (``planners.rl.train.RLConfig``), and flies
every method with the shared evaluation (``tsymp compare``'s ``compare_methods``):
success, collisions, control cost, terminal error, compute to obtain, env steps
consumed, without disturbance and with Gaussian action noise.

The success-vs-wall-time curve: an SB3 run is trained in ``--curve-points`` equal
segments (``train_rl(resume=True)``) and evaluated after each; an RLlib run gives its
final point. The planners' compute times are marked on it as vertical lines.

Writes ``benchmarks/results/rl_vs_planner.json`` (``--out``; seeds, budgets and timesteps
recorded), one bar chart per scenario and condition and ``rl_vs_planner_curve_<scenario>.png``.

Run (RLlib rows need the ``rllib`` extra in the same venv; rows of a missing backend are
skipped)::

    python benchmarks/rl_vs_planner.py --budget-s 1800              # 30 minutes per agent
    python benchmarks/rl_vs_planner.py --budget-s 1800 --reuse      # re-evaluate
    python benchmarks/rl_vs_planner.py --quick                      # minutes: checks it runs
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import asdict
from typing import Any

from planners.evaluation.compare import compare_methods, markdown_table, write_comparison
from planners.evaluation.rollout import EvaluationConfig, evaluate_policy
from tsymp_env.atomic_io import write_json
from tsymp_env.builtins import make_scenario

RESULTS = os.path.join("benchmarks", "results")
#: name -> (built-in, make_scenario options)
SCENARIOS: dict[str, tuple[str, dict[str, Any]]] = {
    "single_obstacle": ("single_obstacle", {"drag": 1.0}),
    "four_agents": ("four_agents", {}),
    "room_swap_8": ("room_swap", {"n_agents": 8}),
    "room_swap_16": ("room_swap", {"n_agents": 16}),
    "maze": ("maze", {}),
}
RL_METHODS = ("sb3-ppo", "sb3-sac", "rllib-ppo", "rllib-sac")
PLAN_METHODS = ("tsympocnet", "ipopt")


def _plan(builtin: str, options: dict, method: str, seed: int, margin: float, out: str,
          reuse: bool, quick: bool) -> dict[str, Any]:
    from planners.cli import main

    code = 0
    if not (reuse and os.path.exists(os.path.join(out, "plan.npz"))):
        argv = ["plan", "--scenario", builtin, "--method", method, "--seed", str(seed),
                "--margin", str(margin), "--out", out, "--no-progress"]
        if "n_agents" in options:
            argv += ["--agents", str(options["n_agents"])]
        if "drag" in options:
            argv += ["--drag", str(options["drag"])]
        if quick and method == "tsympocnet":
            argv += ["--steps-scale", "0.02"]
        if quick and method == "ipopt":
            argv += ["--time-limit", "60"]
        start = time.perf_counter()
        code = main(argv)
        print(f"  planned with {method} (exit {code}) in {time.perf_counter() - start:.0f} s",
              flush=True)
    return {"method": method, "seed": seed, "margin": margin, "dir": out, "exit_code": code,
            "ok": os.path.exists(os.path.join(out, "plan.npz"))}


def _success(run_dir: str, scenario: Any, episodes: int, seed: int) -> float:
    from planners.rl.policy import load_policy

    config = EvaluationConfig(episodes=episodes, seed=seed, view="gym")
    report = evaluate_policy(load_policy(run_dir), scenario, config)
    return float(report["aggregate"]["success_rate"])


def _train_sb3(scenario: Any, algo: str, seed: int, out: str, budget_s: float, points: int,
               episodes: int, reuse: bool, config: Any = None) -> list[tuple[float, float]]:
    from planners.rl.train import train_rl

    curve: list[tuple[float, float]] = []
    if reuse and os.path.exists(os.path.join(out, "model.zip")):
        with open(os.path.join(out, "run.json"), encoding="utf-8") as f:
            run = json.load(f)
        return [tuple(p) for p in run.get("curve", [])]
    for k in range(points):
        run = train_rl(scenario, algo=algo, mode="shared", seed=seed, out_dir=out,
                       timesteps=10**9, time_budget_s=budget_s / points, progress=False,
                       resume=k > 0, config=config)
        curve.append((run["training_seconds"], _success(out, scenario, episodes, seed)))
        print(f"  {algo} (SB3) segment {k + 1}/{points}: {run['total_timesteps']} steps in "
              f"{run['training_seconds']:.0f} s, success {curve[-1][1]:.2f}", flush=True)
    run["curve"] = curve
    write_json(os.path.join(out, "run.json"), run, indent=1)
    return curve


def _train_rllib(scenario: Any, algo: str, seed: int, out: str, budget_s: float,
                 episodes: int, reuse: bool, runners: int,
                 config: Any = None) -> list[tuple[float, float]]:
    from planners.rl.rllib import train_rllib

    if not (reuse and os.path.exists(os.path.join(out, "checkpoint"))):
        run = train_rllib(scenario, algo=algo, seed=seed, out_dir=out, timesteps=10**9,
                          time_budget_s=budget_s, num_env_runners=runners, progress=False,
                          config=config)
        print(f"  {algo} (RLlib) {run['total_timesteps']} steps in "
              f"{run['training_seconds']:.0f} s", flush=True)
    with open(os.path.join(out, "run.json"), encoding="utf-8") as f:
        run = json.load(f)
    return [(run["training_seconds"], _success(out, scenario, episodes, seed))]


def _installed(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def _plot_curve(name: str, curves: dict[str, list], plans: list[dict], rows: list[dict],
                path: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for i, (label, points) in enumerate(curves.items()):
        if points:
            t, s = zip(*points)
            ax.plot(t, s, "o-", color=f"C{i}", label=label)
    for j, row in enumerate(r for r in rows if "plan" in r):
        ax.axvline(row["compute_s"], ls="--", color=f"C{len(curves) + j}", alpha=0.7,
                   label=f"{row['method']}: {row['compute_s']:.0f} s, success "
                         f"{row['success_rate']:.2f}")
    ax.set_xscale("log")
    ax.set(xlabel="training / planning wall time (s)", ylabel="success rate", ylim=(-0.05, 1.05),
           title=f"{name}: success against compute")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _rl_config(text: str) -> Any:
    """--rl-config: a JSON object of RLConfig fields."""
    from planners.rl.train import RLConfig

    try:
        fields = json.loads(text)
        if not isinstance(fields, dict):
            raise ValueError(f"a JSON object is needed, got {type(fields).__name__}")
        return RLConfig(**{k: tuple(v) if isinstance(v, list) else v
                           for k, v in fields.items()})
    except (ValueError, TypeError) as err:
        raise argparse.ArgumentTypeError(f"{text!r}: {err}") from None


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=SCENARIOS)
    parser.add_argument("--rl", nargs="+", default=list(RL_METHODS), choices=RL_METHODS,
                        help="RL methods (default all; a backend not installed is skipped)")
    parser.add_argument("--planners", nargs="*", default=list(PLAN_METHODS),
                        choices=PLAN_METHODS)
    parser.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.005],
                        help="safety margins of the plans (default 0 and 5 mm)")
    parser.add_argument("--reference", nargs="+", choices=("plan", "spline"), default=["plan"],
                        help="what each plan's tracking row follows, one row each (tsymp "
                             "compare's --reference; default plan)")
    parser.add_argument("--budget-s", type=float, default=1800.0,
                        help="wall-time budget per RL training run (default 1800)")
    parser.add_argument("--curve-points", type=int, default=6,
                        help="SB3 segments, each evaluated for the curve (default 6)")
    parser.add_argument("--curve-episodes", type=int, default=10,
                        help="episodes per curve point (default 10)")
    parser.add_argument("--num-env-runners", type=int, default=1,
                        help="RLlib env runners (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of plans and RL runs")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.02],
                        help="action-noise levels of the evaluation (default 0 0.02)")
    parser.add_argument("--runs", default="runs/rl_vs_planner", help="plans and models go here")
    parser.add_argument("--out", default=None,
                        help="results JSON (default benchmarks/results/rl_vs_planner.json, "
                             "rl_vs_planner_quick.json with --quick)")
    parser.add_argument("--rl-config", type=_rl_config, default=None, metavar="JSON",
                        help="RL runs: RLConfig settings that differ from the defaults, as a "
                             "JSON object, e.g. '{\"n_copies\": 1, \"sac_gradient_steps\": "
                             "-1}'; give a --tag with it")
    parser.add_argument("--tag", default=None,
                        help="suffix of the RL runs' directories and row names (a variant)")
    parser.add_argument("--reuse", action="store_true",
                        help="reuse plans and models already in --runs")
    parser.add_argument("--quick", action="store_true",
                        help="single_obstacle, 20 s budgets, 2 curve points, 2 episodes, "
                             "short plans: checks the benchmark runs")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.rl_config is not None and not args.tag:
        parser.error("--rl-config needs a --tag (the variant's runs go beside the defaults')")
    if args.quick:
        args.scenarios, args.budget_s, args.curve_points = ["single_obstacle"], 20.0, 2
        args.episodes = args.curve_episodes = 2
        args.margins, args.planners = [0.0], ["tsympocnet"]
        args.runs = args.runs + "_quick"
    out_json = args.out or os.path.join(
        RESULTS, "rl_vs_planner_quick.json" if args.quick else "rl_vs_planner.json")
    os.makedirs(os.path.dirname(os.path.abspath(out_json)), exist_ok=True)
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    results, skipped = [], []
    for name in args.scenarios:
        builtin, options = SCENARIOS[name]
        scenario = make_scenario(builtin, **options)
        print(f"{name} (drag {scenario.drag}, {scenario.n_agents} drones)", flush=True)
        base = os.path.join(args.runs, name)
        plans = [_plan(builtin, options, m, args.seed, r,
                       os.path.join(base, m if r == 0 else f"{m}_margin{r:g}"), args.reuse,
                       args.quick)
                 for m in args.planners for r in args.margins]
        curves, models = {}, []
        for method in args.rl:
            backend, algo = method.split("-")
            if not _installed("stable_baselines3" if backend == "sb3" else "ray"):
                skipped.append(f"{name}: {method} (backend not installed)")
                continue
            method = method if not args.tag else f"{method}-{args.tag}"
            out = os.path.join(base, method)
            if backend == "sb3":
                curve = _train_sb3(scenario, algo, args.seed, out, args.budget_s,
                                   args.curve_points, args.curve_episodes, args.reuse,
                                   args.rl_config)
            else:
                curve = _train_rllib(scenario, algo, args.seed, out, args.budget_s,
                                     args.curve_episodes, args.reuse, args.num_env_runners,
                                     args.rl_config)
            curves[method] = curve
            models.append(out)
        rows_by_noise = []
        for sigma in args.noise:
            config = EvaluationConfig(episodes=args.episodes, seed=args.seed, action_noise=sigma)
            rows = compare_methods(scenario, plans=[p["dir"] for p in plans if p["ok"]],
                                   models=models, config=config,
                                   references=tuple(args.reference))
            if args.tag:
                for row in rows:
                    if "model" in row:
                        row["method"] += f" [{args.tag}]"
            title = (f"{name} (k = {scenario.drag}), {args.episodes} episodes, action noise "
                     f"{sigma}")
            paths = write_comparison(rows, os.path.join(base, f"noise_{sigma:g}"), title)
            print(f"\n{title}\n{markdown_table(rows)}\n  env steps consumed: "
                  + ", ".join(f"{r['method']} {r['timesteps']}" for r in rows
                              if "timesteps" in r) + "\n", flush=True)
            rows_by_noise.append(rows)
            results.append({"scenario": name, "drag": scenario.drag, "action_noise": sigma,
                            "evaluation": asdict(config), "plans": plans, "models": models,
                            "rows": rows, "chart": paths["png"]})
        curve_png = os.path.join(os.path.dirname(out_json) or ".",
                                 f"rl_vs_planner{'_quick' if args.quick else ''}_curve_"
                                 f"{name}{'_' + args.tag if args.tag else ''}.png")
        _plot_curve(name, curves, plans, rows_by_noise[0] if rows_by_noise else [], curve_png)
        results.append({"scenario": name, "curves": curves, "curve_png": curve_png})
        print(f"  curve: {curve_png}", flush=True)
    write_json(out_json, {
        "benchmark": "rl_vs_planner", "started": started, "quick": args.quick,
        "command": " ".join(["benchmarks/rl_vs_planner.py", *(argv or sys.argv[1:])]),
        "budget_s_per_rl_run": args.budget_s, "seed": args.seed, "skipped": skipped,
        "tag": args.tag, "rl_config": None if args.rl_config is None else asdict(args.rl_config),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "load_average": os.getloadavg()},
        "results": results}, indent=1)
    for line in skipped:
        print(f"skipped {line}")
    print(f"wrote {out_json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
