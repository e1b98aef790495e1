"""Plan the room swap with TSympOCNet, save the plan and print its metrics.

    python examples/plan_room_swap.py --agents 8 --out runs/example
    python examples/plan_room_swap.py --quick      # a few hundred steps (used by the tests)
"""

from __future__ import annotations

import argparse
import os
import sys

from planners import load_plan, plan_scenario, save_plan
from planners.tsympocnet.presets import preset
from tsymp_env.builtins import make_scenario


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/example")
    parser.add_argument("--quick", action="store_true", help="tiny network, few steps")
    args = parser.parse_args(argv)
    scenario = make_scenario("room_swap", n_agents=args.agents)
    config = preset("fast")
    if args.quick:
        config = config.replace(hidden=16, stages=1, adam_steps=200, lbfgs_steps=0, chunk=100,
                                n_times=32, latent_grid=201)
    result = plan_scenario(scenario, config=config, seed=args.seed, n_times=501 if args.quick
                           else 1001)
    os.makedirs(args.out, exist_ok=True)
    path = os.path.join(args.out, "plan.npz")
    save_plan(result.plan, path)
    plan = load_plan(path)  # validated round trip
    m = plan.meta.metrics
    print(f"room_swap M={scenario.n_agents}: cost {m['cost']:.4f} (true {m['cost_true']:.4f}), "
          f"D {m['min_pair_clearance']:.2e}, wall {m['min_wall_clearance']:.2e}, "
          f"{m['runtime_s']:.1f} s, {m['iterations']} iterations -> {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
