"""Batched core: N independent copies of the swarm stepped with `jax.vmap` + `jax.jit`.

The step is :meth:`tsymp_env.core.SwarmCore.step`, the very function the PettingZoo
env calls, vmapped over copies; whole episodes run inside one ``jax.lax.scan``.
Randomness (start jitter, action noise, random events) comes from JAX PRNG keys here,
so batched rollouts are reproducible for equal keys but draw different numbers than the
numpy-seeded PettingZoo env. Events (the scenario's, the ``events`` option's and the
random ones, drawn per copy at reset) apply through the same core as in the PettingZoo
env; a user-given obstacle that would appear on a drone is dropped silently here (the
PettingZoo env raises), since jitted code cannot raise.

Example::

    batch = BatchedDroneSwarm("room_swap", n_envs=1024)
    result = batch.rollout(jax.random.key(0), policy=batch.random_policy)
    result.rewards.sum(axis=(0, 2))   # return of each copy, shape (1024,)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from tsymp_env.builtins import as_scenario
from tsymp_env.checks import check_int
from tsymp_env.core import EnvState, StepOutput, SwarmCore
from tsymp_env.options import EnvOptions, resolve_options
from tsymp_env.scenario import Scenario

__all__ = ["BatchedDroneSwarm", "Rollout"]

#: policy(observations (n_envs, M, obs_dim), key) -> controls (n_envs, M, dim).
Policy = Callable[[jax.Array, jax.Array], jax.Array]


class Rollout(NamedTuple):
    """A batched episode (time-major).

    Attributes:
        positions: Shape (n_steps + 1, n_envs, M, dim), from t = 0.
        velocities: Shape (n_steps + 1, n_envs, M, dim).
        controls: Commanded (clipped) accelerations, shape (n_steps, n_envs, M, dim).
        rewards: Shape (n_steps, n_envs, M).
        clearance: Smallest clearance after each step, shape (n_steps, n_envs, M).
        alive: Drones still in the episode after each step, shape (n_steps, n_envs, M).
        final: The state after the last step (batched `EnvState`).
    """

    positions: Any
    velocities: Any
    controls: Any
    rewards: Any
    clearance: Any
    alive: Any
    final: EnvState


class BatchedDroneSwarm:
    """`n_envs` independent copies of :class:`~tsymp_env.env.DroneSwarmEnv`'s dynamics.

    Args:
        scenario: A `Scenario`, a built-in name or a JSON path.
        n_envs: Number of copies N.
        options: The environment's settings (:class:`~tsymp_env.options.EnvOptions`);
            ``render_mode`` must be None.
        **env_kwargs: Fields of `EnvOptions` (the keyword arguments of `DroneSwarmEnv`:
            ``dt``, ``action_noise``, the reward weights, ...), overriding `options`.

    Attributes:
        core: The shared `SwarmCore`.
    """

    def __init__(self, scenario: Scenario | str | os.PathLike[str], *, n_envs: int,
                 options: EnvOptions | None = None, **env_kwargs: Any) -> None:
        n_envs = check_int("n_envs", n_envs, minimum=1)
        options = resolve_options(options, **env_kwargs)
        if options.render_mode is not None:
            raise ValueError("`render_mode` is not supported by the batched core; render "
                             "single episodes with DroneSwarmEnv or tsymp_env.render")
        self.scenario = as_scenario(scenario)
        self.options: EnvOptions = options
        self.core: SwarmCore = SwarmCore(scenario=self.scenario, options=options)
        self.n_envs = n_envs
        self.dt = self.core.dt
        self.max_steps = self.core.max_steps
        self.reset = jax.jit(self._reset)
        self.step = jax.jit(self._step)
        self._rollouts: dict[tuple, Any] = {}

    @property
    def obs_dim(self) -> int:
        return self.core.obs_dim

    def _reset(self, key: jax.Array) -> tuple[EnvState, StepOutput]:
        """Batched reset: start positions jittered uniformly in a ball (see the env)."""
        s = self.scenario
        n, m, d = self.n_envs, s.n_agents, s.dim
        dtype = jnp.zeros(()).dtype
        starts = jnp.broadcast_to(jnp.asarray(s.starts, dtype), (n, m, d))
        jitter = self.options.start_jitter
        if jitter > 0:
            k_dir, k_rad = jax.random.split(key)
            direction = jax.random.normal(k_dir, (n, m, d), dtype)
            direction = direction / jnp.maximum(
                jnp.linalg.norm(direction, axis=-1, keepdims=True), 1e-30)
            r = jitter * jax.random.uniform(k_rad, (n, m, 1), dtype) ** (1.0 / d)
            starts = starts + r * direction
        velocities = jnp.broadcast_to(jnp.asarray(s.start_velocities, dtype), (n, m, d))
        events = self.core.fixed_events
        if self.core.random_events.any:  # one draw per copy, from its own key
            keys = jax.random.split(jax.random.fold_in(key, 1), n)
            events = jax.vmap(self.core.draw_events, in_axes=(0, None))(keys, events)
            return jax.vmap(self.core.reset, in_axes=(0, 0, None, 0))(starts, velocities, None,
                                                                       events)
        return jax.vmap(self.core.reset, in_axes=(0, 0, None, None))(starts, velocities, None,
                                                                      events)

    def _step(self, states: EnvState, controls: jax.Array,
              key: jax.Array | None = None) -> tuple[EnvState, StepOutput]:
        """Batched step: controls (n_envs, M, dim); `key` draws the action noise."""
        noise, sigma = None, self.options.action_noise
        if sigma > 0:
            if key is None:
                raise ValueError("`key` is required when action_noise > 0")
            noise = sigma * jax.random.normal(key, controls.shape,
                                                          states.positions.dtype)
        return jax.vmap(self.core.step)(states, controls, noise)

    def random_policy(self, obs: jax.Array, key: jax.Array) -> jax.Array:
        """Uniform random accelerations in the action box, (n_envs, M, dim)."""
        a = self.scenario.max_acceleration
        return jax.random.uniform(key, (*obs.shape[:-1], self.scenario.dim), obs.dtype, -a, a)

    def zero_policy(self, obs: jax.Array, key: jax.Array) -> jax.Array:
        """Zero accelerations, (n_envs, M, dim)."""
        del key
        return jnp.zeros((*obs.shape[:-1], self.scenario.dim), obs.dtype)

    def rollout(self, key: jax.Array, *, policy: Policy | None = None,
                controls: Any = None, n_steps: int | None = None) -> Rollout:
        """Runs whole episodes of every copy inside one `lax.scan` (jitted once per policy).

        Args:
            key: PRNG key (jitter, noise and the policy's randomness).
            policy: ``policy(obs, key) -> controls`` on batched arrays; or
            controls: Open-loop accelerations, shape (n_steps, n_envs or 1, M, dim).
            n_steps: Steps to run (default `max_steps`, or the length of `controls`).

        Returns:
            The batched trajectory.
        """
        if (policy is None) == (controls is None):
            raise ValueError("give exactly one of `policy` or `controls`")
        s = self.scenario
        if controls is not None:
            controls = jnp.asarray(controls)
            shape_ok = (controls.ndim == 4 and controls.shape[2:] == (s.n_agents, s.dim)
                        and controls.shape[1] in (1, self.n_envs))
            if not shape_ok:
                raise ValueError(f"`controls` must have shape (n_steps, {self.n_envs} or 1, "
                                 f"{s.n_agents}, {s.dim}), got {controls.shape}")
            n_steps = controls.shape[0] if n_steps is None else n_steps
            if n_steps != controls.shape[0]:
                raise ValueError(f"`n_steps` {n_steps} differs from len(controls) "
                                 f"{controls.shape[0]}")
        n_steps = self.max_steps if n_steps is None else n_steps
        n_steps = check_int("n_steps", n_steps, minimum=1)
        cache = (policy, n_steps, controls is None)
        if cache not in self._rollouts:
            self._rollouts[cache] = jax.jit(
                lambda k, u: self._scan(k, policy, u, n_steps))
        return self._rollouts[cache](key, controls)

    def _scan(self, key: jax.Array, policy: Policy | None, controls: Any,
              n_steps: int) -> Rollout:
        k_reset, k_run = jax.random.split(key)
        states, out = self._reset(k_reset)

        def body(carry: tuple[EnvState, jax.Array], xs: Any) -> tuple[Any, tuple]:
            state, obs = carry
            k, u_open = xs
            k_pol, k_noise = jax.random.split(k)
            u = policy(obs, k_pol) if policy is not None else jnp.broadcast_to(
                u_open, state.positions.shape)
            u = jnp.clip(u.astype(state.positions.dtype), -self.scenario.max_acceleration,
                         self.scenario.max_acceleration)
            u = jnp.where(state.alive[..., None], u, 0.0)
            new_state, step_out = self._step(state, u, k_noise)
            return (new_state, step_out.obs), (new_state.positions, new_state.velocities, u,
                                               step_out.reward, step_out.clearance,
                                               new_state.alive)

        keys = jax.random.split(k_run, n_steps)
        final, (w, v, u, r, c, alive) = jax.lax.scan(body, (states, out.obs), (keys, controls))
        final_state = final[0]
        return Rollout(positions=jnp.concatenate([states.positions[None], w]),
                       velocities=jnp.concatenate([states.velocities[None], v]),
                       controls=u, rewards=r, clearance=c, alive=alive, final=final_state)
