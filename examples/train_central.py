"""Centralised SAC (or PPO) on the Gymnasium view: one agent, joint observation and action.

The agent sees every drone's observation concatenated and outputs every drone's
acceleration (``tsymp_env.gym_env.DroneSwarmGymEnv`` behind
``planners.rl.envs.HorizonTerminal``). The run is scored by the shared evaluation.

    .venv/bin/python examples/train_central.py --algo sac      # about 5 minutes on 2 cores
    .venv/bin/python examples/train_central.py --quick         # seconds (a smoke run)
"""

from __future__ import annotations

import argparse
import sys

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy
from planners.rl.policy import load_policy
from planners.rl.train import RLConfig, train_rl


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="single_obstacle")
    parser.add_argument("--algo", choices=("ppo", "sac"), default="sac")
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    parser.add_argument("--time-budget", type=float, default=300.0, metavar="SECONDS")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/examples/central")
    parser.add_argument("--quick", action="store_true", help="a tiny run (for the tests)")
    args = parser.parse_args(argv)
    config = (RLConfig(n_copies=1, ppo_n_steps=64, ppo_batch_size=64, sac_learning_starts=20,
                       sac_batch_size=16) if args.quick else None)
    timesteps = 64 if args.quick else args.timesteps
    run = train_rl(args.scenario, algo=args.algo, mode="central", timesteps=timesteps,
                   seed=args.seed, out_dir=args.out, config=config,
                   time_budget_s=None if args.quick else args.time_budget,
                   progress=not args.quick)
    print(f"trained {run['total_timesteps']} steps in {run['training_seconds']:.0f} s")

    policy = load_policy(args.out)
    report = evaluate_policy(policy, policy.scenario,
                             EvaluationConfig(episodes=1 if args.quick else 10, view="gym"))
    a = report["aggregate"]
    print(f"success {a['success_rate']:.2f}, terminal error {a['terminal_error']['mean']:.3f}, "
          f"control cost {a['cost_control']['mean']:.3f}, collision steps "
          f"{a['collision_steps']['mean']:.1f}; curve: {args.out}/training_curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
