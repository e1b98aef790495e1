"""What a plan policy reads: the environment's configuration and the state in the observations.

[`env_spec`][planners.policies.observation.env_spec] takes the scenario, dt, step
count and substeps from a ``DroneSwarmEnv``, a ``DroneSwarmGymEnv`` or a wrapper of
either; [`state_from_observation`][planners.policies.observation.state_from_observation]
recovers every drone's position and velocity and the time from the observations (the
first 3 dim + 1 entries of each drone's observation; the layout is the observation table
of [`DroneSwarmEnv`][tsymp_env.env.DroneSwarmEnv]).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tsymp_env.scenario import Scenario

__all__ = ["EnvSpec", "env_spec", "state_from_observation"]


class EnvSpec:
    """What a policy needs to know about an environment: scenario, dt, steps, substeps."""

    def __init__(self, scenario: Scenario, dt: float, n_steps: int, n_substeps: int = 1):
        self.scenario, self.dt, self.n_steps, self.n_substeps = scenario, dt, n_steps, n_substeps


def env_spec(env: Any) -> EnvSpec:
    """The spec of a ``DroneSwarmEnv``, a ``DroneSwarmGymEnv`` or a wrapper of either."""
    for _ in range(8):  # unwrap to the DroneSwarmEnv (it knows its substeps)
        if hasattr(env, "possible_agents") and hasattr(env, "scenario"):
            break
        inner = next((getattr(env, a) for a in ("env", "par_env", "unwrapped", "aec_env")
                      if getattr(env, a, None) not in (None, env)), None)
        if inner is None:
            break
        env = inner
    if not hasattr(env, "scenario") or not hasattr(env, "dt"):
        raise TypeError(f"`env` must be a DroneSwarmEnv or DroneSwarmGymEnv (with `scenario` "
                        f"and `dt`), got {type(env).__name__}")
    scenario, dt = env.scenario, float(env.dt)
    n_steps = int(getattr(env, "n_steps", None) or round(scenario.horizon / dt))
    options = getattr(env, "options", None)  # tsymp_env.options.EnvOptions
    n_substeps = getattr(options, "n_substeps", None) or getattr(env, "n_substeps", 1)
    return EnvSpec(scenario, dt, n_steps, int(n_substeps))


def state_from_observation(observations: dict[str, np.ndarray] | np.ndarray, n_agents: int,
                           dim: int, horizon: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Global state from the observations (a ParallelEnv dict or a flat joint vector).

    Args:
        observations: ``{"drone_i": obs_i}`` or the Gymnasium view's flat joint
            observation, shape (n_agents * obs_dim,).
        n_agents: Number of drones M.
        dim: Spatial dimension.
        horizon: T, to turn the observed time remaining / T into a time.

    Returns:
        positions (M, dim), velocities (M, dim) (NaN for an agent missing from the dict)
        and the time t.

    Raises:
        ValueError: On a wrong size or an observation that is too short.
    """
    if isinstance(observations, dict):
        rows = np.full((n_agents, 3 * dim + 1), np.nan)
        for agent, obs in observations.items():
            i = int(str(agent).rsplit("_", 1)[-1])
            if not 0 <= i < n_agents:
                raise KeyError(f"unknown agent {agent!r}; expected drone_0..drone_{n_agents - 1}")
            obs = np.asarray(obs, np.float64).ravel()
            if obs.size < 3 * dim + 1:
                raise ValueError(f"observation of {agent!r} must have at least {3 * dim + 1} "
                                 f"entries, got {obs.size}")
            rows[i] = obs[: 3 * dim + 1]
        if not observations:
            raise ValueError("`observations` is empty: no live agent to act for")
    else:
        flat = np.asarray(observations, np.float64).ravel()
        if flat.size % n_agents or flat.size // n_agents < 3 * dim + 1:
            raise ValueError(f"flat observation must have n_agents * obs_dim entries with "
                             f"obs_dim >= {3 * dim + 1} (n_agents = {n_agents}), got {flat.size}")
        rows = flat.reshape(n_agents, -1)[:, : 3 * dim + 1]
    tau = np.nanmax(rows[:, 3 * dim])
    return rows[:, :dim], rows[:, dim:2 * dim], float((1.0 - tau) * horizon)
