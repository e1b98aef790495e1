"""Re-planning: re-solve from the observed state over the remaining horizon, track in between."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from planners.plan import Plan
from planners.policies.base import Planner, _PolicyBase, _Tracker, make_tracker
from planners.policies.observation import env_spec
from planners.policies.reference import check_plan_matches
from tsymp_env.checks import check_int
from tsymp_env.metrics import clearance_minima
from tsymp_env.scenario import Scenario

__all__ = ["ReplanningPolicy"]


class ReplanningPolicy(_PolicyBase):
    """Re-solves from the current state over the remaining horizon; tracks in between.

    Every `every` steps, or as soon as the largest position error from the current
    plan exceeds `error_threshold`, the policy builds the scenario "from the
    observed state to the goals in the remaining time T - t", calls
    ``planner.plan(scenario, warm_start)`` with the warm start the previous call
    returned (give the planner a small step budget), shifts the new plan to
    absolute time, and tracks it with a fresh LQR (`PlanTrackingPolicy`'s gains).
    A re-plan that cannot be made (the observed state overlaps, the planner
    raises), that the planner reports as not converged (``plan.meta.metric("converged")``
    False, as IPOPT does when a perturbed start violates the inflated constraints),
    or whose planned path comes closer than `min_plan_clearance` to a collision
    (true radius; a small budget may not finish the job) is counted in :attr:`stats`
    and the current plan is kept.

    Args:
        planner: Any object with ``plan(scenario, warm_start) -> (Plan, warm_start)``.
        plan: The first plan (e.g. loaded from ``plan.npz``); planned on the first
            call when None.
        env: The environment (checked against the plan; dt and substeps are used).
        warm_start: Warm start for the first re-plan (e.g. the first plan's parameters).
        every: Re-plan every this many steps (>= 1).
        error_threshold: Also re-plan when the position error exceeds this (None: off).
        min_remaining_steps: No re-plan with fewer steps left than this.
        min_plan_clearance: Reject a re-plan whose least planned clearance (against the
            true radius) is below this; None accepts every re-plan.
        dt: As for `PlanTrackingPolicy` when no `env` is given.
        n_substeps: As for `PlanTrackingPolicy` when no `env` is given.
        **tracking: LQR weights of `PlanTrackingPolicy` (q_position, q_velocity, r,
            terminal_scale).
    """

    def __init__(self, planner: Planner, *, plan: Plan | None = None, env: Any = None,
                 scenario: Scenario | None = None, warm_start: Any = None, every: int = 20,
                 error_threshold: float | None = None, min_remaining_steps: int = 10,
                 min_plan_clearance: float | None = 0.0, dt: float | None = None,
                 n_substeps: int = 1, sampling: str = "midpoint",
                 **tracking: float):
        if not callable(getattr(planner, "plan", None)):
            raise TypeError(f"`planner` must have a `plan(scenario, warm_start)` method, got "
                            f"{type(planner).__name__}")
        every = check_int("every", every, minimum=1)
        if error_threshold is not None and not error_threshold > 0:
            raise ValueError(f"`error_threshold` must be > 0 or None, got {error_threshold!r}")
        min_remaining_steps = check_int("min_remaining_steps", min_remaining_steps, minimum=1)
        base = plan.scenario if plan is not None else scenario
        if base is None:
            if env is None:
                raise ValueError("give a `plan`, a `scenario` or an `env` to plan for")
            base = env_spec(env).scenario
        defaults = {"q_position": 100.0, "q_velocity": 10.0, "r": 1.0, "terminal_scale": 10.0}
        unknown = sorted(set(tracking) - set(defaults))
        if unknown:
            raise ValueError(f"unknown tracking option(s) {unknown}; allowed are {list(defaults)}")
        self.planner, self.every, self.error_threshold = planner, every, error_threshold
        self.min_remaining_steps, self.sampling = min_remaining_steps, sampling
        self.min_plan_clearance = min_plan_clearance
        self.weights = {**defaults, **{k: float(v) for k, v in tracking.items()}}
        self.initial_plan, self.initial_warm_start = plan, warm_start
        self._configure(base, env, dt, n_substeps, 0.0 if plan is None else plan.margin)
        self._first: _Tracker | None = None
        self.reset()

    def bind(self, env: Any) -> ReplanningPolicy:
        spec = env_spec(env)
        if self.initial_plan is not None:
            check_plan_matches(self.initial_plan.scenario, spec.scenario,
                               margin=self.initial_plan.margin)
        else:
            check_plan_matches(self.scenario, spec.scenario)
        if (not np.isclose(spec.dt, self.dt) or spec.n_steps != self.n_steps
                or spec.n_substeps != self.n_substeps):
            self._first = None
        self.scenario, self.dt, self.n_steps = spec.scenario, spec.dt, spec.n_steps
        self.n_substeps = spec.n_substeps
        self.reset()
        return self

    def reset(self) -> None:
        """Back to the first plan and warm start (call at an episode's start)."""
        self.tracker = self._first
        self.warm_start = self.initial_warm_start
        self.last_plan_step: int | None = None if self._first is None else 0
        self.stats: dict[str, Any] = {"replans": 0, "replan_failures": 0, "replan_rejected": 0,
                                      "replan_seconds": 0.0, "failures": []}

    def _track(self, plan: Plan, k0: int) -> _Tracker:
        return make_tracker(plan, self.scenario, self.dt, k0, self.n_steps, self.n_substeps,
                            self.sampling, self.weights)

    def _replan(self, positions: np.ndarray, velocities: np.ndarray, k: int) -> bool:
        s, t = self.scenario, k * self.dt
        try:
            sub = s.replace(name=f"{s.name}_from_step_{k}", starts=positions,
                            start_velocities=velocities, horizon=s.horizon - t)
        except ValueError as err:  # the observed state overlaps: keep the current plan
            self._failed(k, err)
            return False
        start = time.perf_counter()
        try:
            plan, warm = self.planner.plan(sub, self.warm_start)
            if plan.meta.metric("converged") is False:
                self.stats["replan_rejected"] += 1
                raise ValueError(f"re-plan rejected: the planner did not converge (status "
                                 f"{plan.meta.metric('status')!r})")
            if self.min_plan_clearance is not None:
                least = clearance_minima(s, np.asarray(plan.positions))["min_clearance"]
                if least is not None and least < self.min_plan_clearance:
                    self.stats["replan_rejected"] += 1
                    raise ValueError(f"re-plan rejected: its least clearance {least:.4g} is "
                                     f"below min_plan_clearance = {self.min_plan_clearance}")
            shifted = plan._replace(times=np.asarray(plan.times, np.float64) + t)
            tracker = self._track(shifted, k)
        except (ValueError, RuntimeError, FloatingPointError) as err:
            self._failed(k, err)
            return False
        finally:
            self.stats["replan_seconds"] += time.perf_counter() - start
        self.tracker, self.warm_start, self.last_plan_step = tracker, warm, k
        self.stats["replans"] += 1
        return True

    def _failed(self, k: int, err: Exception) -> None:
        self.stats["replan_failures"] += 1
        self.stats["failures"].append(f"step {k}: {type(err).__name__}: {err}")
        if self.last_plan_step is not None:
            self.last_plan_step = k  # try again `every` steps later, not at every step

    def act(self, positions: np.ndarray, velocities: np.ndarray, t: float) -> np.ndarray:
        k = self._step_index(t)
        if k == 0 and self.last_plan_step not in (None, 0):
            self.reset()  # a new episode
        if self.tracker is None:
            if self.initial_plan is not None:
                self._first = self._track(self.initial_plan, 0)
                self.tracker, self.last_plan_step = self._first, 0
            elif not self._replan(positions, velocities, k):
                raise RuntimeError(f"the first plan failed: {self.stats['failures'][-1]}")
        due = k - self.last_plan_step >= self.every
        if (not due and self.error_threshold is not None
                and k > self.last_plan_step):
            due = self.tracker.position_error(positions, k) > self.error_threshold
        if due and self.n_steps - k >= self.min_remaining_steps and k > self.last_plan_step:
            # An agent missing from the observations is assumed on its plan.
            j = int(np.clip(k - self.tracker.k0, 0, self.tracker.reference.n_steps))
            w = np.where(np.isnan(positions), self.tracker.reference.positions[j], positions)
            v = np.where(np.isnan(velocities), self.tracker.reference.velocities[j], velocities)
            self._replan(w, v, k)
        return self.tracker.control(positions, velocities, k)
