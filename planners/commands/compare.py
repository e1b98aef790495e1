"""``tsymp compare``: planners and RL agents on one scenario, one evaluation, one table.

Every method is flown by :func:`planners.evaluation.evaluate_policy` with the same
:class:`~planners.evaluation.EvaluationConfig` (episodes, seeds, disturbances): a plan as
replay and LQR tracking policies (``--plan``), an SB3 run from ``tsymp train-rl``
(``--model``, SB3 or RLlib) through ``predict`` on the Gymnasium view. The table has, per method:
success rate, collisions, control cost, terminal error, the compute it took to obtain
the policy (planning or training wall time) and the policy's time per step.
"""

from __future__ import annotations

import argparse
import os

from planners.commands import add_scenario_arguments, scenario_from_args
from planners.evaluation.compare import compare_methods, markdown_table, write_comparison
from planners.evaluation.rollout import EvaluationConfig
from planners.extras import require_extra

__all__ = ["register", "run"]

def register(sub: argparse._SubParsersAction) -> None:
    from planners.commands.evaluate import _wind

    parser = sub.add_parser(
        "compare", help="evaluate plans and RL agents side by side on one scenario",
        description="Fly each --plan (replay and LQR tracking) and each --model (SB3 run of "
                    "`tsymp train-rl`) with the same seeded evaluation; print and write a "
                    "markdown table, compare.json and a bar chart.")
    add_scenario_arguments(parser)
    parser.add_argument("--plan", action="append", default=[], metavar="DIR",
                        help="plan.npz or directory of `tsymp plan` (repeatable)")
    parser.add_argument("--model", action="append", default=[], metavar="DIR",
                        help="run directory of `tsymp train-rl` (repeatable)")
    parser.add_argument("--reference", nargs="+", choices=("plan", "spline"), default=["plan"],
                        help="what each plan's tracking row follows, one row each: plan, its "
                             "own states (default); spline, the spline through its positions")
    parser.add_argument("--episodes", type=int, default=20, help="seeded episodes (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="episode i uses seed S + i")
    parser.add_argument("--action-noise", type=float, default=0.0, metavar="SIGMA",
                        help="std of Gaussian noise on each acceleration component per step")
    parser.add_argument("--wind", type=_wind, default=None, metavar="VX,VY",
                        help="constant wind acceleration")
    parser.add_argument("--start-jitter", type=float, default=0.0, metavar="R",
                        help="start positions perturbed uniformly within radius R")
    parser.add_argument("--goal-tolerance", type=float, default=0.02, metavar="D",
                        help="success: every drone within D of its goal at T (default 0.02)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="output directory (default runs/compare/<scenario>)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    require_extra("render", "matplotlib", feature="the bar chart compare.png")
    if args.model:
        from planners.rl.policy import require_run_extra

        for model in args.model:
            require_run_extra(model)
    scenario = scenario_from_args(args)
    if args.wind is not None and len(args.wind) != scenario.dim:
        raise ValueError(f"--wind must have {scenario.dim} components for {scenario.name!r}, "
                         f"got {len(args.wind)}")
    config = EvaluationConfig(episodes=args.episodes, seed=args.seed,
                              action_noise=args.action_noise, wind=args.wind,
                              start_jitter=args.start_jitter, goal_tolerance=args.goal_tolerance)
    rows = compare_methods(scenario, plans=args.plan, models=args.model, config=config,
                           references=tuple(args.reference))
    title = (f"{scenario.name}: {config.episodes} episode(s), action noise "
             f"{config.action_noise}, wind {config.wind}, start jitter {config.start_jitter}")
    from dataclasses import asdict

    paths = write_comparison(rows, args.out or os.path.join("runs", "compare", scenario.name),
                             title, {"scenario": scenario.name, "config": asdict(config)})
    print(title)
    print(markdown_table(rows))
    for path in paths.values():
        print(f"wrote {path}")
    return 0
