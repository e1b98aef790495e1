"""Which control to hold over an environment step when replaying a plan open loop.

Replays two kinds of exact plans in ``DroneSwarmEnv`` with each sampling of
:mod:`planners.reference` (midpoint, average, start) and prints the largest position
error from the planned path over the episode, for several step lengths dt:

- smooth: the cubic rest-to-rest path of 3 drones on parallel lanes with drag k = 1,
  controls u = w'' + k v|v| on a fine grid (like TSympOCNet's u = B^T p);
- held: a drag-free plan whose control is held constant on 50 intervals (like the
  IPOPT baseline's zero-order hold), replayed at dt = T/100 .. T/400.

Usage: ``python benchmarks/replay_sampling.py``
"""

from __future__ import annotations

import numpy as np

from planners.evaluate import rollout
from planners.plan import PLAN_FORMAT, PLAN_SCHEMA_VERSION, Plan
from planners.policy import PlanReplayPolicy
from planners.reference import SAMPLINGS
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.scenario import Scenario


def lanes(drag: float) -> Scenario:
    ys = np.array([-0.3, 0.0, 0.3])
    return Scenario(name="lanes_3", dim=2, horizon=10.0, drag=drag, radius=0.02,
                    room=[[-0.545, 0.545]] * 2, starts=np.c_[np.full(3, -0.4), ys],
                    goals=np.c_[np.full(3, 0.4), ys])


def _meta(s: Scenario) -> dict:
    return {"format": PLAN_FORMAT, "schema_version": PLAN_SCHEMA_VERSION,
            "scenario": s.to_dict(), "planner": "exact", "config": {}, "metrics": {}}


def smooth_plan(s: Scenario, times: np.ndarray) -> Plan:
    """w = w0 + (wT - w0)(3 tau^2 - 2 tau^3), u = w'' + k v|v|."""
    tau = (times / s.horizon)[:, None, None]
    d = (s.goals - s.starts)[None]
    w = s.starts + d * (3 * tau**2 - 2 * tau**3)
    v = d * (6 * tau - 6 * tau**2) / s.horizon
    u = d * (6 - 12 * tau) / s.horizon**2 + s.drag * v * np.abs(v)
    return Plan(times, w, v, u, np.concatenate([u, u], -1), _meta(s))


def held_plan(s: Scenario, n_intervals: int, per_interval: int = 20) -> Plan:
    """Drag-free, u held on each interval at the smooth plan's mid-interval value."""
    h = s.horizon / n_intervals
    held = smooth_plan(s, (np.arange(n_intervals) + 0.5) * h).controls
    r = np.linspace(0.0, h, per_interval + 1)[:-1, None, None]
    w, v, ws, vs, us = s.starts, s.start_velocities, [], [], []
    for u in held:
        ws.append(w + v * r + 0.5 * u * r**2)
        vs.append(v + u * r)
        us.append(np.broadcast_to(u, ws[-1].shape))
        w, v = w + v * h + 0.5 * u * h**2, v + u * h
    ws, vs, us = (np.concatenate([*a, b[None]]) for a, b in ((ws, w), (vs, v), (us, held[-1])))
    return Plan(np.linspace(0.0, s.horizon, len(ws)), ws, vs, us,
                np.concatenate([us, us], -1), _meta(s))


def error(plan: Plan, s: Scenario, n_steps: int, sampling: str) -> float:
    env = DroneSwarmEnv(s, dt=s.horizon / n_steps)
    flown = rollout(PlanReplayPolicy(plan, env, sampling=sampling), env, seed=0)
    planned = np.stack([np.stack([np.interp(flown.times, plan.times, plan.positions[:, i, j])
                                  for j in range(s.dim)], -1) for i in range(s.n_agents)], 1)
    return float(np.abs(flown.positions - planned).max())


def main() -> None:
    cases = {"smooth, k = 1": (lanes(1.0), lambda s: smooth_plan(s, np.linspace(0, 10, 4001)),
                               (25, 50, 100, 200)),
             "held on 50 intervals, k = 0": (lanes(0.0), lambda s: held_plan(s, 50),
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
