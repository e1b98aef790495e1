"""Which control to hold over an environment step when replaying a plan open loop.

Replays two kinds of exact plans in ``DroneSwarmEnv`` with each sampling of
:mod:`planners.policies.reference` (midpoint, average, start) and prints the largest position
error from the planned path over the episode, for several step lengths dt:

- smooth: the cubic rest-to-rest path of 3 drones on parallel lanes with drag k = 1,
  controls u = w'' + k v|v| on a fine grid (like TSympOCNet's u = B^T p);
- held: a drag-free plan whose control is held constant on 50 intervals (like the
  IPOPT baseline's zero-order hold), replayed at dt = T/100 .. T/400.

Usage: ``python benchmarks/replay_sampling.py``
"""

from __future__ import annotations

import numpy as np

from planners.evaluation.rollout import rollout
from planners.guesses.closed_form import cubic_plan, held_control_plan
from planners.plan import Plan
from planners.policies.reference import SAMPLINGS
from planners.policies.replay import PlanReplayPolicy
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.scenario import Scenario


def lanes(drag: float) -> Scenario:
    ys = np.array([-0.3, 0.0, 0.3])
    return Scenario(name="lanes_3", dim=2, horizon=10.0, drag=drag, radius=0.02,
                    room=[[-0.545, 0.545]] * 2, starts=np.c_[np.full(3, -0.4), ys],
                    goals=np.c_[np.full(3, 0.4), ys])


def error(plan: Plan, s: Scenario, n_steps: int, sampling: str) -> float:
    env = DroneSwarmEnv(s, dt=s.horizon / n_steps)
    policy = PlanReplayPolicy(plan, env, sampling=sampling, feedforward="sampled")
    flown = rollout(policy, env, seed=0)
    planned = np.stack([np.stack([np.interp(flown.times, plan.times, plan.positions[:, i, j])
                                  for j in range(s.dim)], -1) for i in range(s.n_agents)], 1)
    return float(np.abs(flown.positions - planned).max())


def main() -> None:
    cases = {"smooth, k = 1": (lanes(1.0), lambda s: cubic_plan(s, 4001),
                               (25, 50, 100, 200)),
             "held on 50 intervals, k = 0": (lanes(0.0),
                                             lambda s: held_control_plan(s, 50, per_interval=20),
                                             (100, 200, 400))}
    for name, (s, make, steps) in cases.items():
        plan = make(s)
        print(f"{name}: max position error from the plan")
        print(f"  {'dt':>8} " + " ".join(f"{m:>10}" for m in SAMPLINGS))
        for n in steps:
            errs = [error(plan, s, n, m) for m in SAMPLINGS]
            print(f"  {s.horizon / n:>8.4f} " + " ".join(f"{e:>10.2e}" for e in errs))


if __name__ == "__main__":
    main()
