"""Open-loop replay of a plan."""

from __future__ import annotations

from typing import Any

import numpy as np

from planners.plan import Plan
from planners.policies.base import _PolicyBase
from planners.policies.observation import env_spec
from planners.policies.reference import check_plan_matches, resample_plan

__all__ = ["PlanReplayPolicy"]


class PlanReplayPolicy(_PolicyBase):
    """Open loop: holds the plan's control over each environment step, ignoring the state.

    The held control is the plan's control at the middle of the step (``sampling``
    "midpoint"): of the three samplings it tracks best across plans, second order in
    dt for smooth plans and exact for plans held piecewise constant on a coarser
    grid; see :mod:`planners.policies.reference` and the measured comparison in
    ``docs/policies.md``.

    Args:
        plan: The plan to replay.
        env: The environment it will act in (checked against the plan; its dt is used).
        dt: Step length when no `env` is given (default T / 200, the environment's).
        sampling: "midpoint" (default), "average" or "start".

    Raises:
        ValueError: If the plan does not match `env` (agents, dimension, horizon,
            radius, drag, walls, obstacles, starts, goals).
    """

    def __init__(self, plan: Plan, env: Any = None, *, dt: float | None = None,
                 sampling: str = "midpoint"):
        self.plan, self.sampling = plan, sampling
        self._configure(plan.scenario, env, dt, 1, plan.margin)
        self.reference = resample_plan(plan, self.dt, self.n_steps, sampling=sampling)

    def bind(self, env: Any) -> PlanReplayPolicy:
        spec = env_spec(env)
        check_plan_matches(self.plan.scenario, spec.scenario, margin=self.plan.margin)
        if not np.isclose(spec.dt, self.dt) or spec.n_steps != self.n_steps:
            self.__init__(self.plan, env, sampling=self.sampling)
        return self

    def act(self, positions: np.ndarray, velocities: np.ndarray, t: float) -> np.ndarray:
        return self.reference.controls[self._step_index(t)].copy()
