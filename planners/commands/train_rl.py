"""``tsymp train-rl``: train a PPO or SAC agent (stable-baselines3 or RLlib) on a scenario."""

from __future__ import annotations

import argparse

from planners.commands import add_scenario_arguments, scenario_from_args
from planners.extras import require_extra

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "train-rl", help="train a PPO or SAC agent (stable-baselines3 or RLlib) on a scenario",
        description="Train PPO or SAC on the drone-swarm environment, decentralised with "
                    "parameter sharing (--mode shared, one policy for every drone) or "
                    "centralised (--mode central, the Gymnasium view). Writes DIR/model.zip, "
                    "vecnormalize.pkl, run.json (scenario, reward settings, seeds), "
                    "scenario.json, monitor.csv and training_curve.png. Needs the `rl` and "
                    "`render` extras. With --backend rllib: one shared policy through "
                    "RLlib's multi-agent API, on a local Ray or the cluster at --address; "
                    "writes DIR/checkpoint (RLlib's format), run.json, scenario.json and "
                    "progress.csv. Needs the `rllib` extra.")
    add_scenario_arguments(parser)
    parser.add_argument("--algo", choices=("ppo", "sac"), required=True)
    parser.add_argument("--backend", choices=("sb3", "rllib"), default="sb3",
                        help="stable-baselines3 (extra rl) or RLlib (extra rllib) (default sb3)")
    parser.add_argument("--num-env-runners", type=int, default=0, metavar="N",
                        help="rllib: remote sampling actors (default 0: the driver samples)")
    parser.add_argument("--num-learners", type=int, default=0, metavar="N",
                        help="rllib: remote learner actors (default 0: the driver learns)")
    parser.add_argument("--address", default=None, metavar="HOST:PORT",
                        help="rllib: address of a running Ray cluster (default: a local Ray)")
    parser.add_argument("--timesteps", type=int, default=300_000, metavar="N",
                        help="training timesteps, one per drone-step in mode shared "
                             "(default 300000)")
    parser.add_argument("--mode", choices=("shared", "central"), default="shared",
                        help="shared: one policy per drone (parameter sharing); central: one "
                             "agent for the joint observation and action (default shared)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--random-obstacles", type=int, default=0, metavar="N",
                        help="pop-up obstacles drawn at every training reset (default 0)")
    parser.add_argument("--random-goal-changes", type=int, default=0, metavar="N",
                        help="goal changes drawn at every training reset (default 0)")
    parser.add_argument("--random-failures", type=int, default=0, metavar="N",
                        help="drone failures drawn at every training reset (default 0)")
    parser.add_argument("--n-copies", type=int, default=None, metavar="N",
                        help="swarm copies stepped together (default 16 for PPO, 8 for SAC)")
    parser.add_argument("--time-budget", type=float, default=None, metavar="SECONDS",
                        help="stop after this much wall time")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="run directory (default runs/rl/<scenario>_<algo>_<mode>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in DIR for --timesteps more steps")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(func=run)


def _config(args: argparse.Namespace):
    """The `RLConfig` of the command line (defaults but for the options given)."""
    from planners.rl.train import RLConfig

    random = {"--random-obstacles": args.random_obstacles,
              "--random-goal-changes": args.random_goal_changes,
              "--random-failures": args.random_failures}
    if args.resume and any(random.values()):
        given = ", ".join(f"{k} {v}" for k, v in random.items() if v)
        raise ValueError(f"--resume keeps the run's own training settings; got {given} "
                         f"(train a new run with them instead)")
    return RLConfig(n_copies=args.n_copies, random_obstacles=args.random_obstacles,
                    random_goal_changes=args.random_goal_changes,
                    random_failures=args.random_failures)


def _run_rllib(args: argparse.Namespace) -> int:
    if args.mode != "shared" or args.resume:
        raise ValueError("--backend rllib trains mode shared from scratch; --mode central and "
                         "--resume are options of --backend sb3")
    require_extra("rllib", "ray", "torch", feature="--backend rllib")
    from planners.rl.rllib import train_rllib

    scenario = scenario_from_args(args)
    out = args.out or f"runs/rl/{scenario.name}_{args.algo}_rllib"
    run_info = train_rllib(scenario, algo=args.algo, timesteps=args.timesteps, seed=args.seed,
                           out_dir=out, config=_config(args),
                           time_budget_s=args.time_budget,
                           num_env_runners=args.num_env_runners,
                           num_learners=args.num_learners, address=args.address,
                           progress=not args.no_progress)
    print(f"trained {args.algo} (RLlib, shared) on {scenario.name}: "
          f"{run_info['total_timesteps']} drone-steps in {run_info['training_seconds']:.1f} s "
          f"(seed {args.seed}, {args.num_env_runners} env runner(s), {args.num_learners} "
          f"learner(s))")
    print(f"wrote {out}/checkpoint, run.json, progress.csv")
    print(f"evaluate: tsymp evaluate --model {out}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.backend == "rllib":
        return _run_rllib(args)
    if args.num_env_runners or args.num_learners or args.address is not None:
        raise ValueError("--num-env-runners, --num-learners and --address are options of "
                         "--backend rllib")
    # Checked before training: the curve (matplotlib) is drawn only once training ends.
    require_extra("rl", "stable_baselines3", "torch")
    require_extra("render", "matplotlib")
    from planners.rl.train import train_rl

    scenario = scenario_from_args(args)
    config = _config(args)
    out = args.out or f"runs/rl/{scenario.name}_{args.algo}_{args.mode}"
    run_info = train_rl(scenario, algo=args.algo, timesteps=args.timesteps, mode=args.mode,
                        seed=args.seed, out_dir=out, resume=args.resume, config=config,
                        time_budget_s=args.time_budget, progress=not args.no_progress)
    segment = run_info["segments"][-1]
    print(f"trained {args.algo} ({args.mode}) on {scenario.name}: {segment['timesteps']} steps "
          f"in {segment['seconds']:.1f} s (seed {segment['seed']}; run total "
          f"{run_info['total_timesteps']} steps, {run_info['training_seconds']:.1f} s)")
    print(f"wrote {out}/model.zip, run.json, monitor.csv, training_curve.png")
    print(f"evaluate: tsymp evaluate --model {out}")
    return 0
