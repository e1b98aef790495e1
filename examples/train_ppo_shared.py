"""Decentralised PPO with parameter sharing: one policy flies every drone of four_agents.

Each drone is one slot of an SB3 VecEnv (``planners.rl.envs.SharedSwarmVecEnv``): the
policy sees only that drone's observation (own state, goal offset, time left, nearest
neighbours, nearest obstacle). The run is then scored by the shared evaluation, the
same code that scores the planners.

    .venv/bin/python examples/train_ppo_shared.py              # about 5 minutes on 2 cores
    .venv/bin/python examples/train_ppo_shared.py --quick      # seconds (a smoke run)
"""

from __future__ import annotations

import argparse
import sys

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy
from planners.rl.policy import load_policy
from planners.rl.train import RLConfig, train_rl


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="four_agents")
    parser.add_argument("--timesteps", type=int, default=2_000_000)
    parser.add_argument("--time-budget", type=float, default=300.0, metavar="SECONDS")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/examples/ppo_shared")
    parser.add_argument("--quick", action="store_true", help="a tiny run (for the tests)")
    args = parser.parse_args(argv)
    config = RLConfig(n_copies=2, ppo_n_steps=64, ppo_batch_size=128) if args.quick else None
    timesteps = 512 if args.quick else args.timesteps
    run = train_rl(args.scenario, algo="ppo", mode="shared", timesteps=timesteps,
                   seed=args.seed, out_dir=args.out, config=config,
                   time_budget_s=None if args.quick else args.time_budget,
                   progress=not args.quick)
    print(f"trained {run['total_timesteps']} drone-steps in {run['training_seconds']:.0f} s")

    policy = load_policy(args.out)
    report = evaluate_policy(policy, policy.scenario,
                             EvaluationConfig(episodes=1 if args.quick else 10, view="gym",
                                              action_noise=0.02))
    a = report["aggregate"]
    print(f"success {a['success_rate']:.2f}, terminal error {a['terminal_error']['mean']:.3f}, "
          f"control cost {a['cost_control']['mean']:.3f}, collision steps "
          f"{a['collision_steps']['mean']:.1f}; curve: {args.out}/training_curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
