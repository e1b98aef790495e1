"""Stable-baselines3 views of the drone-swarm environment: shared (one slot per drone) and central.

Two ways in, both on the environment's own pure step (:class:`tsymp_env.core.SwarmCore`):

- :class:`SharedSwarmVecEnv` (decentralised, parameter sharing): an SB3 ``VecEnv`` whose
  slots are the drones of ``n_copies`` independent copies of ``DroneSwarmEnv``
  (slot ``e * M + i`` is drone i of copy e). One policy acts for every drone from its
  own observation. The copies step together in one ``jax.jit(jax.vmap(core.step))``
  call, about 20 times faster than stepping ``n_copies`` PettingZoo shells one by one,
  and :func:`tests.test_sb3` checks it reproduces ``DroneSwarmEnv`` step for step.
- :func:`make_central_vec_env` (centralised): ``DummyVecEnv`` of the Gymnasium view
  :class:`tsymp_env.gym_env.DroneSwarmGymEnv` (joint observation, joint action) behind
  :class:`HorizonTerminal`.

Why not SuperSuit: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` run on
``DroneSwarmEnv`` with supersuit 3.11 and SB3 2.9 (``tests/test_sb3.py`` checks), but
``PPO(seed=...)`` fails on its ``ConcatVecEnv`` (no ``seed``), its actions are in
physical units rather than SB3's preferred [-1, 1], and it steps the copies one
Python call each. The adapter here fixes all three in about 100 lines.

Both views rescale actions from [-1, 1] to the scenario's ``max_acceleration``, as the
Gymnasium view does, and both report the end of an episode as terminal. The episode
ends at ``max_steps`` with the terminal penalty on the distance to the goal and the
time remaining / T is part of every observation, so t = T is a true terminal state of
the finite-horizon problem: bootstrapping a value past it (what SB3 does for
``TimeLimit.truncated``) would add a value that does not exist.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from tsymp_env.checks import check_int
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.gym_env import DroneSwarmGymEnv
from tsymp_env.options import EnvOptions, resolve_options
from tsymp_env.scenario import Scenario

__all__ = ["HorizonTerminal", "SharedSwarmVecEnv", "make_central_vec_env"]


class HorizonTerminal(gymnasium.Wrapper):
    """Reports the end of an episode of the Gymnasium view as termination.

    ``DroneSwarmGymEnv`` truncates at ``max_steps``, where the terminal penalty is paid
    and the observed time remaining reaches its end: for SB3 that is a terminal state
    (no bootstrapping), so ``terminated = terminated or truncated`` and ``truncated`` is
    always False. Observations, actions and rewards pass through unchanged; the last
    step's info adds ``final_goal_distance`` (largest over the drones) and
    ``collision_steps`` (drone-steps with negative clearance in the episode).
    """

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        self._collisions = 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._collisions += int(np.sum(info["collided"]))
        done = bool(terminated or truncated)
        if done:  # episode summaries for the monitor CSV, as SharedSwarmVecEnv writes them
            info["final_goal_distance"] = float(np.max(info["goal_distance"]))
            info["collision_steps"] = self._collisions
        return obs, reward, done, False, info


def make_central_vec_env(scenario: Scenario, n_envs: int, *, options: EnvOptions | None = None,
                         **env_kwargs: Any) -> DummyVecEnv:
    """``n_envs`` copies of the centralised Gymnasium view (:class:`HorizonTerminal`).

    `options` and `env_kwargs` (fields of :class:`~tsymp_env.options.EnvOptions`) are
    validated here, once, and shared by the copies.
    """
    n_envs = check_int("n_envs", n_envs, minimum=1)
    options = resolve_options(options, **env_kwargs)
    return DummyVecEnv([lambda: HorizonTerminal(DroneSwarmGymEnv(scenario, options=options))
                        for _ in range(n_envs)])


_BATCHED: dict[Any, tuple[Any, Any]] = {}


def _batched(core: Any) -> tuple[Any, Any]:
    """jit(vmap) of the core's reset and step, shared by adapters of one compiled core
    (``DroneSwarmEnv`` shares one core between envs of equal configuration)."""
    if core not in _BATCHED:
        if len(_BATCHED) >= 32:
            _BATCHED.pop(next(iter(_BATCHED)))
        _BATCHED[core] = jax.jit(jax.vmap(core.reset)), jax.jit(jax.vmap(core.step))
    return _BATCHED[core]


class SharedSwarmVecEnv(VecEnv):
    """Every drone of `n_copies` copies of ``DroneSwarmEnv`` as one SB3 ``VecEnv`` slot.

    Observation of a slot: the drone's observation of ``DroneSwarmEnv`` (same space).
    Action of a slot: the drone's acceleration over ``max_acceleration``, in [-1, 1]
    (clipped). Reward: the drone's reward of ``DroneSwarmEnv`` (the same weights).
    All copies start and end their episodes together (every episode lasts
    ``max_steps``); at the end every slot is done, its info holds
    ``terminal_observation``, ``TimeLimit.truncated`` (False: see the module docstring),
    ``final_goal_distance`` (the drone's final distance to its goal) and
    ``collision_steps`` (its steps with negative clearance), and the copies are reset.

    Args:
        scenario: The scenario (or a built-in name or JSON path).
        n_copies: Independent copies of the swarm stepped together, >= 1.
        options: The environment's settings (:class:`~tsymp_env.options.EnvOptions`);
            ``on_collision`` must be "continue" and ``render_mode`` None.
        **env_kwargs: Fields of ``EnvOptions`` (dt, reward weights, disturbances, ...),
            overriding `options`.

    Raises:
        ValueError: On a bad `n_copies` or ``on_collision="terminate"`` (drones leaving
            mid-episode would leave slots without an episode).
    """

    def __init__(self, scenario: Scenario | str, n_copies: int = 8, *,
                 options: EnvOptions | None = None, **env_kwargs: Any) -> None:
        n_copies = check_int("n_copies", n_copies, minimum=1)
        options = resolve_options(options, **env_kwargs)  # validates the settings
        if options.terminate_on_collision:
            raise ValueError(f"SharedSwarmVecEnv needs on_collision='continue', got "
                             f"{options.on_collision!r}")
        if options.render_mode is not None:
            raise ValueError("SharedSwarmVecEnv does not render; evaluate with "
                             "planners.evaluation (which can write a GIF)")
        self.env = DroneSwarmEnv(scenario, options=options)
        self.scenario = self.env.scenario
        core = self.env._core
        self.n_copies, self.n_agents = n_copies, self.scenario.n_agents
        self.render_mode = None
        obs_space = self.env.observation_space(self.env.possible_agents[0])
        act_space = gymnasium.spaces.Box(-1.0, 1.0, (self.scenario.dim,), dtype=np.float32)
        super().__init__(n_copies * self.n_agents, obs_space, act_space)
        self._reset_fn, self._step_fn = _batched(core)
        self._dtype = jnp.zeros(()).dtype
        self._rng = np.random.default_rng()
        self._state = None
        self._actions: np.ndarray | None = None
        self._collisions = np.zeros(self.num_envs, np.int64)

    # ------------------------------------------------------------------ VecEnv
    def reset(self) -> np.ndarray:
        if self._seeds[0] is not None:
            self._rng = np.random.default_rng(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        return self._reset_copies()

    def _reset_copies(self) -> np.ndarray:
        s, n = self.scenario, self.n_copies
        starts = np.broadcast_to(s.starts, (n, *s.starts.shape)).astype(np.float64)
        jitter = self.env.options.start_jitter
        if jitter > 0:  # as DroneSwarmEnv._reset_arrays, per copy
            direction = self._rng.normal(size=starts.shape)
            direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-300)
            r = jitter * self._rng.uniform(size=(*starts.shape[:2], 1)) ** (
                1.0 / s.dim)
            starts = starts + r * direction
        velocities = np.broadcast_to(s.start_velocities, starts.shape)
        self._state, out = self._reset_fn(jnp.asarray(starts, self._dtype),
                                          jnp.asarray(velocities, self._dtype), None,
                                          self._draw_events())
        self._collisions[:] = 0
        return self._slots(out.obs)

    def _draw_events(self) -> Any:
        """Each copy's random events, drawn as ``DroneSwarmEnv`` draws them (after the
        jitter, one key per copy from the generator); None without random events."""
        if self.env._draw is None:
            return None
        drawn = [self.env._episode_schedule(self._rng) for _ in range(self.n_copies)]
        return jax.tree.map(lambda *rows: jnp.stack(rows), *drawn)

    def step_async(self, actions: np.ndarray) -> None:
        if self._state is None:
            raise RuntimeError("step() called before reset(); call reset() first")
        a = np.asarray(actions, np.float64).reshape(self.num_envs, -1)
        if a.shape != (self.num_envs, self.scenario.dim) or not np.all(np.isfinite(a)):
            raise ValueError(f"`actions` must be finite of shape ({self.num_envs}, "
                             f"{self.scenario.dim}), got shape {np.shape(actions)}")
        self._actions = a

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        s, n, m = self.scenario, self.n_copies, self.n_agents
        u = (np.clip(self._actions, -1.0, 1.0) * s.max_acceleration).reshape(n, m, s.dim)
        sigma = self.env.options.action_noise
        noise = (self._rng.normal(0.0, sigma, u.shape) if sigma > 0 else np.zeros(u.shape))
        self._state, out = self._step_fn(self._state, jnp.asarray(u, self._dtype),
                                         jnp.asarray(noise, self._dtype))
        obs = self._slots(out.obs)
        rewards = np.asarray(out.reward, np.float32).reshape(-1)
        self._collisions += np.asarray(out.collided).reshape(-1)
        finished = bool(int(self._state.step[0]) >= self.env.max_steps)
        dones = np.full(self.num_envs, finished)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if finished:
            goal = np.asarray(out.goal_distance, np.float64).reshape(-1)
            for j, info in enumerate(infos):
                info.update(terminal_observation=obs[j], final_goal_distance=float(goal[j]),
                            collision_steps=int(self._collisions[j]))
                info["TimeLimit.truncated"] = False
            obs = self._reset_copies()
        return obs, rewards, dones, infos

    def _slots(self, obs: jax.Array) -> np.ndarray:
        return np.array(obs, dtype=np.float32).reshape(self.num_envs, -1)

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError(f"SharedSwarmVecEnv has no per-slot attribute {attr_name!r} to set")

    def env_method(self, method_name: str, *args: Any, indices: Any = None,
                   **kwargs: Any) -> list[Any]:
        method = getattr(self.env, method_name)
        return [method(*args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
