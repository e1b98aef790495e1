"""Plans known in closed form, for testing policies without a trained planner.

``cubic_plan``: the cubic Hermite path from (w0, v0) to (wT, vT) in time tau. It is
dynamically exact for any drag (u = w'' + k v|v|), and without drag it is the
minimum-energy solution of the unconstrained problem, with the costates of that
LQ problem (p_v = u, p_w = -u', a constant).

``CubicPlanner``: the same as a planner (``plan(scenario, warm_start)``), so the
re-planning policy can be tested end to end in milliseconds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planners.plan import PLAN_FORMAT, PLAN_SCHEMA_VERSION, Plan
from tsymp_env.scenario import Scenario


def cubic_plan(scenario: Scenario, n_points: int = 2001, *, margin: float = 0.0) -> Plan:
    """The cubic Hermite plan of `scenario` on `n_points` uniform times."""
    tau = scenario.horizon
    t = np.linspace(0.0, tau, n_points)[:, None, None]
    w0, wT = scenario.starts[None], scenario.goals[None]
    v0, vT = scenario.start_velocities[None], scenario.goal_velocities[None]
    # w(t) = a + b t + c t^2 + d t^3 with the four boundary conditions.
    a, b = w0, v0
    c = (3 * (wT - w0) - (2 * v0 + vT) * tau) / tau**2
    d = (2 * (w0 - wT) + (v0 + vT) * tau) / tau**3
    w = a + b * t + c * t**2 + d * t**3
    v = b + 2 * c * t + 3 * d * t**2
    acc = 2 * c + 6 * d * t
    u = acc + scenario.drag * v * np.abs(v)
    p_w = np.broadcast_to(-6 * d, u.shape)
    meta = {"format": PLAN_FORMAT, "schema_version": PLAN_SCHEMA_VERSION,
            "scenario": scenario.to_dict(), "planner": "cubic", "config": {}, "metrics": {},
            "margin": margin}
    return Plan(times=t[:, 0, 0], positions=w, velocities=v, controls=u,
                costates=np.concatenate([p_w, u], axis=-1), meta=meta)


class CubicPlanner:
    """Plans the cubic Hermite path of a scenario (collision-blind); counts its calls."""

    def __init__(self, n_points: int = 401):
        self.n_points, self.calls = n_points, 0

    def plan(self, scenario: Scenario, warm_start: Any = None) -> tuple[Plan, Any]:
        self.calls += 1
        return cubic_plan(scenario, self.n_points), (warm_start or 0) + 1


def parallel_lanes(n_agents: int = 2, *, drag: float = 0.0, horizon: float = 10.0,
                   max_acceleration: float = 1.0) -> Scenario:
    """Drones on parallel horizontal lanes, left to right: no interaction on the cubic."""
    ys = np.linspace(-0.3, 0.3, n_agents) if n_agents > 1 else np.zeros(1)
    starts = np.stack([np.full(n_agents, -0.4), ys], -1)
    goals = np.stack([np.full(n_agents, 0.4), ys], -1)
    return Scenario(name=f"lanes_{n_agents}", dim=2, horizon=horizon, drag=drag, radius=0.02,
                    room=[[-0.545, 0.545], [-0.545, 0.545]], starts=starts, goals=goals,
                    max_acceleration=max_acceleration)
