"""What the plan policies share: the planner protocol, the LQR tracker, the policy base."""

from __future__ import annotations

from typing import Any

import numpy as np

from planners.plan import Plan
from planners.policies.lqr import tracking_gains
from planners.policies.observation import env_spec, state_from_observation
from planners.policies.reference import PlanReference, check_plan_matches, resample_plan
from planners.registry import Planner  # the one planner protocol, re-exported
from tsymp_env.checks import check_float, check_int
from tsymp_env.options import DEFAULT_STEPS_PER_HORIZON
from tsymp_env.scenario import Scenario

__all__ = ["Planner", "make_tracker"]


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
            dt = (scenario.horizon / DEFAULT_STEPS_PER_HORIZON if dt is None
                  else check_float("dt", dt, minimum=0, exclusive=True))
            self.n_steps = int(round(scenario.horizon / dt))
        self.dt = float(dt)
        self.n_substeps = check_int("n_substeps", n_substeps, minimum=1)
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


def make_tracker(plan: Plan, scenario: Scenario, dt: float, k0: int, n_steps: int,
                 n_substeps: int, sampling: str, weights: dict[str, float]) -> _Tracker:
    """LQR tracker of `plan` (absolute times) over steps k0..n_steps of the grid k dt."""
    reference = resample_plan(plan, dt, n_steps - k0, t0=k0 * dt, sampling=sampling)
    gains = tracking_gains(reference.positions[:-1], reference.velocities[:-1],
                           reference.controls, dt, scenario.drag, n_substeps=n_substeps,
                           pad_to=n_steps, **weights)
    return _Tracker(reference, k0, gains)
