"""`DroneSwarmGymEnv`: the centralised Gymnasium view of `DroneSwarmEnv`."""

from __future__ import annotations

import os
from typing import Any

import gymnasium
import numpy as np

from tsymp_env.env import _CLEARANCE, _COLLIDED, _COST, _GOAL, _REWARD, DroneSwarmEnv
from tsymp_env.events import World
from tsymp_env.options import RENDER_MODES, EnvOptions
from tsymp_env.scenario import Scenario

__all__ = ["DroneSwarmGymEnv"]


class DroneSwarmGymEnv(gymnasium.Env):
    """One centralised agent controls the whole swarm of :class:`DroneSwarmEnv`.

    ## Description

    The same physics, observations and rewards as the PettingZoo env (one jitted call
    per step), seen by a single agent: the joint observation is every drone's
    observation concatenated, the joint action every drone's acceleration, and the
    reward the sum of the drones' rewards.

    ## Action Space

    ``Box(-1, 1, (M * dim,), float32)``: entry ``i * dim + j`` is drone i's acceleration
    component j divided by the scenario's ``max_acceleration`` (so 1 is full thrust).
    Out-of-range finite actions are clipped; NaN/inf or a wrong shape raise
    ``ValueError``.

    ## Observation Space

    ``Box(low, high, (M * obs_dim,), float32)``: entries ``[i * obs_dim, (i + 1) *
    obs_dim)`` are drone i's observation as documented in :class:`DroneSwarmEnv`
    (own position, velocity, goal offset, time left, K neighbours, nearest obstacle).
    A drone that has left (``on_collision="terminate"``) keeps its last position and
    zero velocity in this vector.

    ## Rewards

    The sum over drones of the per-drone rewards of :class:`DroneSwarmEnv` (running
    cost, collision penalty, terminal penalty), a Python float.

    ## Starting State

    As :class:`DroneSwarmEnv`, seeded by ``reset(seed=...)``.

    ## Episode End

    Truncated after ``max_steps`` steps (t = T by default); terminated when every drone
    has left (by collision with ``on_collision="terminate"``, or disabled by an event).
    ``info`` holds the per-drone arrays ``clearance``, ``collided``, ``goal_distance``,
    ``alive``, ``disabled`` (disabled at this step), ``flying`` (flew this step and was
    not disabled at its end), the episode's ``running_cost`` (float), ``world_version``
    and ``events`` (the event dicts fired at this step).

    ## Events

    As :class:`DroneSwarmEnv` (the same core applies them); ``world()`` is the env's.
    A disabled drone's actions are ignored.

    ## Arguments

    ``scenario`` and every keyword argument of :class:`DroneSwarmEnv`.

    ## Version History

    - v0: initial version.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}

    def __init__(self, scenario: Scenario | str | os.PathLike[str] = "room_swap", *,
                 options: EnvOptions | None = None, **kwargs: Any) -> None:
        self._env = DroneSwarmEnv(scenario, options=options, **kwargs)
        self.options: EnvOptions = self._env.options
        self.render_mode = self.options.render_mode
        self.scenario = self._env.scenario
        self.dt = self._env.dt
        m, d = self.scenario.n_agents, self.scenario.dim
        self._core = self._env._core
        low, high = self._core.observation_bounds()
        self.observation_space = gymnasium.spaces.Box(np.tile(low, m), np.tile(high, m),
                                                      dtype=np.float32)
        self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (m * d,), dtype=np.float32)
        self._done = True

    @property
    def env(self) -> DroneSwarmEnv:
        """The PettingZoo env underneath (shares state with this view)."""
        return self._env

    def world(self) -> World:
        """The world as it is now (see `DroneSwarmEnv.world`)."""
        return self._env.world()

    def state(self) -> np.ndarray:
        """Global state: positions, velocities (agent-major), time; see DroneSwarmEnv."""
        return self._env.state()

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._env.np_random = self.np_random  # one generator for jitter and noise
        packed = self._env._reset_arrays()
        self._done = False
        self._alive = np.ones(self.scenario.n_agents, bool)
        return self._split(packed)[0], self._info(packed)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._done:
            raise RuntimeError("step() called before reset() or after the episode ended; "
                               "call reset()")
        m, d = self.scenario.n_agents, self.scenario.dim
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"`action` must be numeric of shape ({m * d},), "
                             f"got {action!r}") from err
        if a.shape != (m * d,):
            raise ValueError(f"`action` must have shape ({m * d},), got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = int(np.flatnonzero(~np.isfinite(a))[0])
            raise ValueError(f"`action` must be finite, got {float(a[bad])!r} at index {bad} "
                             f"(drone_{bad // d})")
        controls = (np.clip(a, -1.0, 1.0) * self.scenario.max_acceleration).reshape(m, d)
        packed = self._env._advance(controls.astype(np.float32))
        obs, reward = self._split(packed)
        alive = np.asarray(self._env._state.alive)
        terminated = not bool(alive.any())
        truncated = (not terminated) and int(self._env._state.step) >= self._env.max_steps
        self._done = terminated or truncated
        return obs, reward, terminated, truncated, self._info(packed)

    def _split(self, packed: np.ndarray) -> tuple[np.ndarray, float]:
        od = self._core.obs_dim
        obs = np.ascontiguousarray(packed[:, :od]).reshape(-1)
        return obs, float(np.sum(packed[:, od + _REWARD], dtype=np.float64))

    def _info(self, packed: np.ndarray) -> dict[str, Any]:
        od = self._core.obs_dim
        extra = packed[:, od:].astype(np.float64)
        disabled = self._env._newly.copy()  # fresh arrays in every info
        flying = self._alive & ~disabled
        self._alive = np.array(self._env._state.alive)
        return {"clearance": extra[:, _CLEARANCE], "collided": extra[:, _COLLIDED] > 0.5,
                "goal_distance": extra[:, _GOAL], "alive": self._alive.copy(),
                "disabled": disabled, "flying": flying,
                "running_cost": float(np.sum(extra[:, _COST])),
                "world_version": self._env._version, "events": list(self._env._fired)}

    def render(self) -> np.ndarray | None:
        return self._env.render()

    def close(self) -> None:
        self._env.close()
