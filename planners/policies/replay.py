"""Open-loop replay of a plan."""

from __future__ import annotations

from typing import Any

import numpy as np

from planners.plan import Plan
from planners.policies.base import _PolicyBase
from planners.policies.feedforward import tracked_controls
from planners.policies.observation import env_spec
from planners.policies.reference import check_plan_matches, resample_plan
from tsymp_env.checks import check_choice

__all__ = ["FEEDFORWARDS", "PlanReplayPolicy"]

FEEDFORWARDS = ("tracked", "sampled")


class PlanReplayPolicy(_PolicyBase):
    """Open loop: holds one control per environment step, fixed before the episode.

    By default (``feedforward="tracked"``) the held controls are the plan's controls
    discretised for the environment (:func:`planners.policies.feedforward.tracked_controls`):
    those that make the undisturbed environment's own integrator fly the plan (along the
    spline through its positions, so a plan whose velocities disagree with its positions
    flies the positions that were checked), so a feasible plan replays without drift.
    ``feedforward="sampled"`` holds the plan's control sampled once per step instead
    (``sampling`` "midpoint", "average" or "start"; see :mod:`planners.policies.reference`
    and the measured comparison in
    ``docs/policies.md``). Either way the policy ignores the state during the episode.

    Args:
        plan: The plan to replay.
        env: The environment it will act in (checked against the plan; its dt and
            substeps are used).
        dt: Step length when no `env` is given (default T / 200, the environment's).
        sampling: How "sampled" takes the control: "midpoint" (default), "average" or
            "start" (also the feed-forward of the tracker behind "tracked").
        feedforward: "tracked" (default) or "sampled".

    Raises:
        ValueError: If the plan does not match `env` (agents, dimension, horizon,
            radius, drag, walls, obstacles, starts, goals), or on an unknown
            `feedforward`.
    """

    def __init__(self, plan: Plan, env: Any = None, *, dt: float | None = None,
                 sampling: str = "midpoint", feedforward: str = "tracked"):
        self.plan, self.sampling = plan, sampling
        self.feedforward = check_choice("feedforward", feedforward, FEEDFORWARDS)
        self._configure(plan.scenario, env, dt, 1, plan.margin)
        self.reference = resample_plan(plan, self.dt, self.n_steps, sampling=sampling)
        if self.feedforward == "tracked":
            controls = tracked_controls(plan, self.scenario, self.dt, self.n_substeps)
            self.reference = self.reference._replace(controls=controls)

    def bind(self, env: Any) -> PlanReplayPolicy:
        spec = env_spec(env)
        check_plan_matches(self.plan.scenario, spec.scenario, margin=self.plan.margin)
        if (not np.isclose(spec.dt, self.dt) or spec.n_steps != self.n_steps
                or spec.n_substeps != self.n_substeps):
            self.__init__(self.plan, env, sampling=self.sampling, feedforward=self.feedforward)
        return self

    def act(self, positions: np.ndarray, velocities: np.ndarray, t: float) -> np.ndarray:
        return self.reference.controls[self._step_index(t)].copy()
