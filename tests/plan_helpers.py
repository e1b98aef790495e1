"""Test helpers: closed-form plans (see `planners.guesses.closed_form`) and a planner around them.

``CubicPlanner``: the cubic plan as a planner (``plan(scenario, warm_start)``), so the
re-planning policy can be tested end to end in milliseconds.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planners.guesses.closed_form import cubic_plan
from planners.plan import Plan
from tsymp_env.scenario import Scenario


class CubicPlanner:
    """Plans the cubic Hermite path of a scenario (collision-blind); counts its calls."""

    def __init__(self, n_points: int = 401):
        self.n_points, self.calls = n_points, 0

    def plan(self, scenario: Scenario, warm_start: Any = None) -> tuple[Plan, Any]:
        self.calls += 1
        return cubic_plan(scenario, self.n_points), (warm_start or 0) + 1


class RecordingCubic(CubicPlanner):
    """The cubic planner, recording the scenarios it was asked to plan."""

    def __init__(self):
        super().__init__()
        self.scenarios = []

    def plan(self, scenario, warm_start=None):
        self.scenarios.append(scenario)
        return super().plan(scenario, warm_start)


def parallel_lanes(n_agents: int = 2, *, drag: float = 0.0, horizon: float = 10.0,
                   max_acceleration: float = 1.0) -> Scenario:
    """Drones on parallel horizontal lanes, left to right: no interaction on the cubic."""
    ys = np.linspace(-0.3, 0.3, n_agents) if n_agents > 1 else np.zeros(1)
    starts = np.stack([np.full(n_agents, -0.4), ys], -1)
    goals = np.stack([np.full(n_agents, 0.4), ys], -1)
    return Scenario(name=f"lanes_{n_agents}", dim=2, horizon=horizon, drag=drag, radius=0.02,
                    room=[[-0.545, 0.545], [-0.545, 0.545]], starts=starts, goals=goals,
                    max_acceleration=max_acceleration)
