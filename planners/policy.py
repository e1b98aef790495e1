"""A plan as a policy: open-loop replay, LQR tracking and re-planning.

Every policy here acts in :class:`tsymp_env.env.DroneSwarmEnv` like any other:

- ``policy(observations)``: the ParallelEnv's observation dict in, the action
  dict out (accelerations in physical units, float32, clipped to the action bound);
- ``policy.predict(observation, state=None, episode_start=None, deterministic=True)``:
  the stable-baselines3 signature on the Gymnasium view ``DroneSwarmGymEnv`` (flat
  joint observation in, joint action in [-1, 1] out), so one evaluation loop
  (:mod:`planners.evaluate`) runs plan policies and SB3 models alike.

What a policy reads: the observation, never ``env.state()``. Each drone's
observation starts with its own position, its own velocity, its goal minus its
position and the time remaining / T (``tsymp_env.env`` documents the layout), so the
observations of all drones carry the exact global state and the time. Reading them
keeps the policies honest (an RL policy sees the same thing), lets them run behind
SB3's ``predict`` with no handle on the environment, and makes replay and tracking
pure functions of the observation (the step index is recovered from the time).
The one thing a policy takes from the environment is its configuration
(scenario, dt, substeps), through the ``env`` argument or :meth:`bind`, and that is
where a plan made for another problem is refused.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

import numpy as np

from planners.lqr import tracking_gains
from planners.observation import EnvSpec, env_spec, state_from_observation
from planners.plan import Plan
from planners.reference import PlanReference, check_plan_matches, resample_plan
from tsymp_env.metrics import clearance_minima
from tsymp_env.scenario import Scenario

__all__ = ["EnvSpec", "PlanReplayPolicy", "PlanTrackingPolicy", "Planner", "ReplanningPolicy",
           "env_spec", "state_from_observation"]


class Planner(Protocol):
    """Anything that plans a scenario, warm-started: ``planners.solve.TSympOCNetPlanner``."""

    def plan(self, scenario: Scenario, warm_start: Any = None) -> tuple[Plan, Any]: ...


class _Tracker:
    """Feed-forward plus LQR feedback on one reference starting at step `k0`."""

    def __init__(self, reference: PlanReference, k0: int, gains: np.ndarray | None):
        self.reference, self.k0, self.gains = reference, k0, gains

    def control(self, positions: np.ndarray, velocities: np.ndarray, k: int) -> np.ndarray:
        j = int(np.clip(k - self.k0, 0, self.reference.n_steps - 1))
        u = self.reference.controls[j].copy()
        if self.gains is not None:
            dx = np.concatenate([positions - self.reference.positions[j],
                                 velocities - self.reference.velocities[j]], axis=-1)
            dx = np.nan_to_num(dx)  # an agent missing from the observations gets feed-forward
            u -= np.einsum("mij,mj->mi", self.gains[j], dx)
        return u

    def position_error(self, positions: np.ndarray, k: int) -> float:
        j = int(np.clip(k - self.k0, 0, self.reference.n_steps))
        err = np.linalg.norm(positions - self.reference.positions[j], axis=-1)
        return float(np.nanmax(err))


class _PolicyBase:
    """The two call conventions and the environment binding of every plan policy."""

    scenario: Scenario

    def _configure(self, scenario: Scenario, env: Any, dt: float | None, n_substeps: int,
                   margin: float = 0.0) -> None:
        if env is not None:
            spec = env_spec(env)
            check_plan_matches(scenario, spec.scenario, margin=margin)
            self.scenario = spec.scenario
            dt, n_substeps, self.n_steps = spec.dt, spec.n_substeps, spec.n_steps
        else:
            self.scenario = scenario
            dt = scenario.horizon / 200 if dt is None else float(dt)
            if not (dt > 0 and np.isfinite(dt)):
                raise ValueError(f"`dt` must be a finite number > 0, got {dt!r}")
            self.n_steps = int(round(scenario.horizon / dt))
        if not (isinstance(n_substeps, int | np.integer) and n_substeps >= 1):
            raise ValueError(f"`n_substeps` must be an int >= 1, got {n_substeps!r}")
        self.dt, self.n_substeps = float(dt), int(n_substeps)
        self.agents = [f"drone_{i}" for i in range(self.scenario.n_agents)]

    def bind(self, env: Any) -> _PolicyBase:
        """Checks that the policy fits `env` (refusing a mismatched plan) and adopts its dt."""
        raise NotImplementedError

    def act(self, positions: np.ndarray, velocities: np.ndarray, t: float) -> np.ndarray:
        """Acceleration of every drone at time t for the given state, shape (M, dim)."""
        raise NotImplementedError

    def _step_index(self, t: float) -> int:
        return int(np.clip(round(t / self.dt), 0, self.n_steps - 1))

    def _clipped(self, u: np.ndarray) -> np.ndarray:
        bound = self.scenario.max_acceleration
        return np.clip(u, -bound, bound)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Action dict for the ParallelEnv observation dict (physical units, clipped)."""
        s = self.scenario
        w, v, t = state_from_observation(observations, s.n_agents, s.dim, s.horizon)
        u = self._clipped(self.act(w, v, t)).astype(np.float32)
        return {agent: u[int(agent.rsplit("_", 1)[-1])].copy() for agent in observations}

    def predict(self, observation: np.ndarray, state: Any = None,
                episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """stable-baselines3's signature on the Gymnasium view.

        Args:
            observation: Flat joint observation, shape (obs_size,) or (n_envs, obs_size).
            state: Unused (returned as is); plan policies carry no recurrent state.
            episode_start: Ignored by replay and tracking (they read the time from the
                observation); the re-planning policy resets its plan where it is true.
            deterministic: Unused; plan policies are deterministic.

        Returns:
            (joint action in [-1, 1] of shape (M * dim,) or (n_envs, M * dim), state).
        """
        obs = np.asarray(observation)
        batch = obs.reshape(1, -1) if obs.ndim == 1 else obs
        s = self.scenario
        starts = (np.zeros(len(batch), bool) if episode_start is None
                  else np.broadcast_to(np.asarray(episode_start, bool), (len(batch),)))
        actions = []
        for row, start in zip(batch, starts):
            if start:
                self.reset()
            w, v, t = state_from_observation(row, s.n_agents, s.dim, s.horizon)
            u = self._clipped(self.act(w, v, t)) / s.max_acceleration
            actions.append(u.reshape(-1).astype(np.float32))
        out = np.stack(actions)
        return (out[0] if obs.ndim == 1 else out), state

    def reset(self) -> None:
        """Forgets per-episode state (none for replay and tracking)."""


class PlanReplayPolicy(_PolicyBase):
    """Open loop: holds the plan's control over each environment step, ignoring the state.

    The held control is the plan's control at the middle of the step (``sampling``
    "midpoint"): of the three samplings it tracks best across plans, second order in
    dt for smooth plans and exact for plans held piecewise constant on a coarser
    grid; see :mod:`planners.reference` and the measured comparison in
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


class PlanTrackingPolicy(_PolicyBase):
    """Closed loop: u = u_plan(t_k) - K_k (x - x_plan(t_k)), clipped to the action bound.

    K_k is the time-varying LQR gain of each drone (block diagonal, see
    :mod:`planners.lqr`): the environment's RK4 step is linearised along the plan and
    the discrete Riccati recursion runs backward once, here in the constructor.

    Args:
        plan: The plan to track.
        env: The environment (checked against the plan; its dt and substeps are used).
        dt: Step length when no `env` is given (default T / 200).
        n_substeps: RK4 substeps when no `env` is given.
        q_position: LQR weight of the position error (per unit time).
        q_velocity: LQR weight of the velocity error.
        r: LQR weight of the control deviation.
        terminal_scale: Terminal weight Q_T = terminal_scale * diag(q_position, q_velocity).
        sampling: Feed-forward control sampling, as for `PlanReplayPolicy`.

    Raises:
        ValueError: If the plan does not match `env`, or on a non-positive weight.
    """

    def __init__(self, plan: Plan, env: Any = None, *, dt: float | None = None,
                 n_substeps: int = 1, q_position: float = 100.0, q_velocity: float = 10.0,
                 r: float = 1.0, terminal_scale: float = 10.0, sampling: str = "midpoint"):
        for key, value, strict in (("q_position", q_position, True), ("q_velocity", q_velocity,
                                   False), ("r", r, True), ("terminal_scale", terminal_scale,
                                                           False)):
            if not (np.isfinite(value) and (value > 0 if strict else value >= 0)):
                raise ValueError(f"`{key}` must be finite and {'>' if strict else '>='} 0, "
                                 f"got {value!r}")
        self.plan, self.sampling = plan, sampling
        self.weights = {"q_position": float(q_position), "q_velocity": float(q_velocity),
                        "r": float(r), "terminal_scale": float(terminal_scale)}
        self._configure(plan.scenario, env, dt, n_substeps, plan.margin)
        self.tracker = make_tracker(plan, self.scenario, self.dt, 0, self.n_steps,
                                    self.n_substeps, sampling, self.weights)

    @property
    def gains(self) -> np.ndarray:
        """LQR gains, shape (n_steps, n_agents, dim, 2 dim)."""
        return self.tracker.gains

    def bind(self, env: Any) -> PlanTrackingPolicy:
        spec = env_spec(env)
        check_plan_matches(self.plan.scenario, spec.scenario, margin=self.plan.margin)
        if (not np.isclose(spec.dt, self.dt) or spec.n_steps != self.n_steps
                or spec.n_substeps != self.n_substeps):
            self.__init__(self.plan, env, sampling=self.sampling, **self.weights)
        return self

    def act(self, positions: np.ndarray, velocities: np.ndarray, t: float) -> np.ndarray:
        return self.tracker.control(positions, velocities, self._step_index(t))


def make_tracker(plan: Plan, scenario: Scenario, dt: float, k0: int, n_steps: int,
                 n_substeps: int, sampling: str, weights: dict[str, float]) -> _Tracker:
    """LQR tracker of `plan` (absolute times) over steps k0..n_steps of the grid k dt."""
    reference = resample_plan(plan, dt, n_steps - k0, t0=k0 * dt, sampling=sampling)
    gains = tracking_gains(reference.positions[:-1], reference.velocities[:-1],
                           reference.controls, dt, scenario.drag, n_substeps=n_substeps,
                           pad_to=n_steps, **weights)
    return _Tracker(reference, k0, gains)


class ReplanningPolicy(_PolicyBase):
    """Re-solves from the current state over the remaining horizon; tracks in between.

    Every `every` steps, or as soon as the largest position error from the current
    plan exceeds `error_threshold`, the policy builds the scenario "from the
    observed state to the goals in the remaining time T - t", calls
    ``planner.plan(scenario, warm_start)`` with the warm start the previous call
    returned (give the planner a small step budget), shifts the new plan to
    absolute time, and tracks it with a fresh LQR (`PlanTrackingPolicy`'s gains).
    A re-plan that cannot be made (the observed state overlaps, the planner
    raises), that the planner reports as not converged (``meta["metrics"]["converged"]``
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
        dt, n_substeps: As for `PlanTrackingPolicy` when no `env` is given.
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
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"`every` must be an int >= 1, got {every!r}")
        if error_threshold is not None and not error_threshold > 0:
            raise ValueError(f"`error_threshold` must be > 0 or None, got {error_threshold!r}")
        if not (isinstance(min_remaining_steps, int) and min_remaining_steps >= 1):
            raise ValueError(f"`min_remaining_steps` must be an int >= 1, got "
                             f"{min_remaining_steps!r}")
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
            if plan.meta.get("metrics", {}).get("converged") is False:
                self.stats["replan_rejected"] += 1
                raise ValueError(f"re-plan rejected: the planner did not converge (status "
                                 f"{plan.meta['metrics'].get('status')!r})")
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
