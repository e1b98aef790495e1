"""The pure core of the drone-swarm environment: one step of physics, observations, rewards.

:class:`SwarmCore` is static configuration (a frozen dataclass built from a
:class:`~tsymp_env.scenario.Scenario`); its methods :meth:`SwarmCore.reset` and
:meth:`SwarmCore.step` are pure functions of the runtime :class:`EnvState` and work
under ``jax.jit``, ``jax.vmap`` and ``jax.lax.scan``. The PettingZoo shell
(:mod:`tsymp_env.env`), the Gymnasium view (:mod:`tsymp_env.gym_env`) and the batched
core (:mod:`tsymp_env.batch`) all call exactly these functions, which in turn use the
shared :func:`~tsymp_env.dynamics.rk4_step` and the clearances of
:mod:`tsymp_env.geometry` (the planners' constraint functions).

Observation of drone i (dim d, K neighbours), ``obs_dim = 4 d + 2 + 2 d K``:

=====================================  ===============================================
index range                            content
=====================================  ===============================================
``[0, d)``                             own position w_i
``[d, 2d)``                            own velocity v_i
``[2d, 3d)``                           goal minus position g_i - w_i
``[3d]``                               time remaining over horizon (T - t) / T
``[3d+1+2dk, 3d+1+2dk+d)``             k-th nearest live drone's position minus own
``[3d+1+2dk+d, 3d+1+2d(k+1))``         k-th nearest live drone's velocity minus own
``[3d+1+2dK]``                         clearance to the nearest obstacle or wall
``[3d+2+2dK, 4d+2+2dK)``               unit direction towards that obstacle or wall
=====================================  ===============================================

Neighbours are sorted nearest first (k = 0 .. K-1) and zero-padded when fewer than K
other drones are present (live or disabled). Every entry is clipped to the finite bounds of
:meth:`SwarmCore.observation_bounds` (so a clearance of +inf, when there is no obstacle
and no wall, reads as the upper bound).

Events (:mod:`tsymp_env.events`, compiled by :mod:`tsymp_env.schedule` into the
`EnvState`'s ``events``) apply by the step time: an event at time t applies at the first
step k with ``k * dt >= t - 1e-9`` (k = 0: at reset), after that step's physics and
before its observations and rewards. An appeared obstacle enters the clearances and the
nearest-obstacle features (one that would appear on top of a present drone is dropped);
the goal features, the terminal reward and ``goal_distance`` follow the current goal; a
disabled drone stops (velocity 0, no more control), leaves the episode at that step
with reward 0 (no terminal penalty) and stays in the other drones' pair clearances and
neighbour features as a static obstacle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsymp_env.dynamics import rk4_step
from tsymp_env.events import AddObstacle, SetGoal, check_events
from tsymp_env.geometry import Geometry, nearest_obstacle, pair_clearance_matrix
from tsymp_env.options import EnvOptions, resolve_options, steps_to_horizon
from tsymp_env.scenario import Box, Circle, Scenario
from tsymp_env.schedule import (
    EventArrays,
    RandomEvents,
    apply_events,
    compile_events,
    merged_obstacles,
)

__all__ = ["CoreParams", "EnvState", "StepOutput", "SwarmCore"]


class EnvState(NamedTuple):
    """Runtime state of one episode (a pytree).

    Attributes:
        positions: Drone centres w, shape (n_agents, dim).
        velocities: Drone velocities v, shape (n_agents, dim).
        step: Steps taken so far, int32 scalar; the time is ``step * dt``.
        alive: Which drones are still in the episode, bool (n_agents,).
        running_cost: Each drone's running cost int 1/2|u|^2 + 1/2 c|v|^2 dt so far,
            shape (n_agents,).
        disabled: Drones disabled by an event, bool (n_agents,) (never alive again).
        goals: Current goals, shape (n_agents, dim).
        goal_velocities: Current goal velocities, shape (n_agents, dim).
        version: Events fired so far, int32 scalar.
        events: The episode's schedule (`EventArrays`); an obstacle dropped because it
            would have appeared on a drone has its step set to `NEVER`.
    """

    positions: Any
    velocities: Any
    step: Any
    alive: Any
    running_cost: Any
    disabled: Any
    goals: Any
    goal_velocities: Any
    version: Any
    events: EventArrays


class StepOutput(NamedTuple):
    """What one step returns besides the new state (per drone, shape (n_agents, ...)).

    Attributes:
        obs: Observations, float32 (n_agents, obs_dim).
        reward: Rewards of this step (0 for drones that had already left).
        clearance: Smallest clearance to any live drone, obstacle or wall.
        collided: Clearance < 0 (only for drones alive during the step).
        goal_distance: |w_i - g_i|.
        terminated: The drone left the episode at this step (collision, or disabled).
        truncated: The drone reached `max_steps` at this step.
        disabled: The drone was disabled by an event at this step.
    """

    obs: Any
    reward: Any
    clearance: Any
    collided: Any
    goal_distance: Any
    terminated: Any
    truncated: Any
    disabled: Any


class CoreParams(NamedTuple):
    """The numbers of a `SwarmCore` as a pytree, so one compiled step serves many settings.

    Passing these as a traced argument (see :meth:`SwarmCore.step`) lets envs that differ
    only in numbers (weights, ``max_steps``, wind, dt, goals, obstacle positions) share
    one compilation; only shapes and the static settings (K, substeps, terminate) force
    a new one.
    """

    geometry: Geometry
    goals: Any
    goal_velocities: Any
    wind: Any
    dt: Any
    drag: Any
    radius: Any
    horizon: Any
    velocity_cost: Any
    max_acceleration: Any
    max_steps: Any
    control_weight: Any
    collision_penalty: Any
    terminal_position_weight: Any
    terminal_velocity_weight: Any
    obs_low: Any
    obs_high: Any


def _scene_extent(scenario: Scenario, events: tuple = (), pad: float = 0.0) -> float:
    """Largest absolute coordinate of the starts, goals, room, obstacles and events."""
    points = [scenario.starts, scenario.goals]
    if scenario.room is not None:
        points.append(scenario.room.T)
    points += [e.goal[None] for e in events if isinstance(e, SetGoal)]
    extra = [e.obstacle for e in events if isinstance(e, AddObstacle)]
    for o in (*scenario.obstacles, *extra):
        if isinstance(o, Circle):
            points.append(np.stack([o.center - o.radius, o.center + o.radius]))
        elif isinstance(o, Box):
            points.append(np.stack([o.low, o.high]))
        else:
            points.append(np.stack([o.start, o.end]) + np.array([[-1.0], [1.0]]) * o.half_width)
    return float(max(np.max(np.abs(p)) for p in points)) + pad


@dataclass(frozen=True, kw_only=True, eq=False)
class SwarmCore:
    """Static configuration and the pure step of the drone-swarm environment.

    `reset` and `step` are pure (the scenario's arrays are constants inside them).
    Construction checks what needs the scenario: that `dt` divides the horizon and
    that `wind` has one component per dimension.

    Args:
        scenario: The scenario.
        options: The environment's settings (step, substeps, K, collision mode, wind,
            action noise, reward weights); the action noise itself is an input of
            `step`, its standard deviation only widens the observation bounds here.
    """

    scenario: Scenario
    options: EnvOptions = field(default_factory=EnvOptions)

    def __post_init__(self) -> None:
        if not isinstance(self.scenario, Scenario):
            raise TypeError(f"`scenario` must be a Scenario, got {self.scenario!r}")
        if not isinstance(self.options, EnvOptions):
            raise TypeError(f"`options` must be an EnvOptions, got {self.options!r}")
        self.options.step_length(self.scenario.horizon)
        self.options.wind_vector(self.scenario.dim)
        if self.options.random_failures > self.n_agents:
            raise ValueError(f"`random_failures` must be at most the number of drones "
                             f"({self.n_agents}), got {self.options.random_failures}")
        events = self.scenario.events + self.options.events
        object.__setattr__(self, "_events", check_events(events, self.scenario)
                           if self.options.events else self.scenario.events)

    @property
    def events(self) -> tuple:
        """The fixed schedule: the scenario's events and the option's, ordered by time."""
        return self._events

    @property
    def random_events(self) -> RandomEvents:
        """The random events of the options (`RandomEvents.any` is False without any)."""
        o, s = self.options, self.scenario
        radius = 3.0 * s.radius if o.random_obstacle_radius is None else o.random_obstacle_radius
        return RandomEvents(scenario=s, dt=self.dt, n_steps=self.n_steps,
                            obstacles=o.random_obstacles, goal_changes=o.random_goal_changes,
                            failures=o.random_failures, window=o.random_event_window,
                            obstacle_radius=radius)

    @property
    def fixed_events(self) -> EventArrays:
        """The fixed schedule as arrays, with empty rows for the random events (numpy)."""
        o = self.options
        return compile_events(self.events, self.scenario, self.dt,
                              extra_circles=o.random_obstacles,
                              extra_goals=o.random_goal_changes)

    def draw_events(self, key: jax.Array, fixed: EventArrays | None = None) -> EventArrays:
        """The fixed schedule plus the random events drawn from `key` (pure)."""
        fixed = self.fixed_events if fixed is None else fixed
        random = self.random_events
        return random.draw(key, fixed) if random.any else fixed

    @property
    def dt(self) -> float:
        """Step length (`options.dt`, or T / 200)."""
        return self.options.step_length(self.scenario.horizon)

    @property
    def n_steps(self) -> int:
        """Steps from t = 0 to the horizon T."""
        return steps_to_horizon(self.scenario.horizon, self.dt)

    @property
    def max_steps(self) -> int:
        """Steps per episode (truncation)."""
        return self.options.episode_steps(self.scenario.horizon)

    @property
    def wind(self) -> np.ndarray:
        """Constant acceleration added to every drone, float64 (dim,)."""
        return self.options.wind_vector(self.scenario.dim)

    @property
    def n_neighbours(self) -> int:
        """K, neighbours in each observation."""
        return self.options.neighbours

    @property
    def n_agents(self) -> int:
        return self.scenario.n_agents

    @property
    def dim(self) -> int:
        return self.scenario.dim

    @property
    def obs_dim(self) -> int:
        """4 dim + 2 + 2 dim K."""
        d = self.dim
        return 4 * d + 2 + 2 * d * self.n_neighbours

    @property
    def geometry(self) -> Geometry:
        return self.scenario.geometry()

    @property
    def static_key(self) -> tuple:
        """What a compiled step depends on besides array shapes and `params`."""
        o = self.options
        return (self.n_agents, self.dim, o.neighbours, o.n_substeps, o.terminate_on_collision,
                self.has_events)

    @property
    def has_events(self) -> bool:
        """Whether any event can happen (fixed or random). Without, the empty schedule is
        a constant of the compiled step, so it compiles exactly as it did before events."""
        return bool(self.events) or self.random_events.any

    @property
    def params(self) -> CoreParams:
        """This core's numbers (numpy; constants unless passed as a traced argument)."""
        s = self.scenario
        low, high = self.observation_bounds()
        f, o = np.float64, self.options
        return CoreParams(
            geometry=self.geometry, goals=s.goals, goal_velocities=s.goal_velocities,
            wind=self.wind, dt=f(self.dt), drag=f(s.drag), radius=f(s.radius),
            horizon=f(s.horizon), velocity_cost=f(s.velocity_cost),
            max_acceleration=f(s.max_acceleration), max_steps=np.int32(self.max_steps),
            control_weight=f(o.control_weight), collision_penalty=f(o.collision_penalty),
            terminal_position_weight=f(o.terminal_position_weight),
            terminal_velocity_weight=f(o.terminal_velocity_weight), obs_low=low,
            obs_high=high)

    def observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Finite (low, high) of one observation, float32 (obs_dim,).

        Drones move with |u| <= max_acceleration + |wind| (+ 10 noise standard
        deviations) from the start velocities, drag only slowing them, for at most
        ``max_steps * dt``: V and P below bound speed and position, and so every entry.
        """
        s, d, K = self.scenario, self.dim, self.n_neighbours
        t_end = self.max_steps * self.dt
        noise = self.options.action_noise
        accel = s.max_acceleration + float(np.max(np.abs(self.wind))) + 10.0 * noise
        o = self.options
        pad = (self.random_events.obstacle_radius if o.random_obstacles else 0.0)
        extent = _scene_extent(s, self.events, pad)
        V = float(np.max(np.abs(s.start_velocities))) + accel * t_end
        P = extent + V * t_end
        C = 2.0 * P + 2.0 * extent + s.radius
        T = s.horizon
        high = np.concatenate([np.full(d, P), np.full(d, V), np.full(d, extent + P), [1.0],
                               np.tile(np.r_[np.full(d, 2 * P), np.full(d, 2 * V)], K),
                               [C], np.ones(d)])
        low = -high
        low[3 * d] = (T - t_end) / T
        low[3 * d + 1 + 2 * d * K] = -C
        return low.astype(np.float32), high.astype(np.float32)

    # ----------------------------------------------------------------- pure part
    def reset(self, positions: jax.Array, velocities: jax.Array,
              params: CoreParams | None = None,
              events: EventArrays | None = None) -> tuple[EnvState, StepOutput]:
        """The state at t = 0 and its observations (rewards zero); events at t = 0 apply.

        Args:
            positions: Start positions, shape (n_agents, dim).
            velocities: Start velocities, shape (n_agents, dim).
            params: This core's `params` as a traced argument, or None for `self.params`.
            events: The episode's schedule (`fixed_events` or `draw_events(key)`), or
                None for `fixed_events`.
        """
        p = self.params if params is None else params
        m = self.n_agents
        positions = jnp.asarray(positions)
        dtype = positions.dtype
        velocities = jnp.asarray(velocities, dtype=dtype)
        events = self.fixed_events if events is None or not self.has_events else events
        step = jnp.zeros((), jnp.int32)
        alive = jnp.ones(m, bool)
        velocities, alive, disabled, newly, goals, goal_velocities, events, version = (
            self._apply_events(p, events, positions, velocities, alive, jnp.zeros(m, bool),
                               step))
        state = EnvState(positions=positions, velocities=velocities, step=step, alive=alive,
                         running_cost=jnp.zeros(m, dtype), disabled=disabled, goals=goals,
                         goal_velocities=goal_velocities, version=version, events=events)
        obs, clearance, goal_distance = self._observe(p, positions, velocities,
                                                      alive | disabled, step, goals, events)
        false = jnp.zeros(m, bool)
        return state, StepOutput(obs=obs, reward=jnp.zeros(m, dtype),
                                 clearance=clearance, collided=false,
                                 goal_distance=goal_distance, terminated=newly,
                                 truncated=false, disabled=newly)

    def step(self, state: EnvState, controls: jax.Array, noise: jax.Array | None = None,
             params: CoreParams | None = None) -> tuple[EnvState, StepOutput]:
        """Advances every live drone by `dt`, then applies the events of the new step.

        Args:
            state: Current state.
            controls: Commanded accelerations u, shape (n_agents, dim); clipped to
                [-max_acceleration, max_acceleration]; ignored for drones that left.
            noise: Acceleration noise added to the applied acceleration, shape
                (n_agents, dim), or None for none.
            params: This core's `params` as a traced argument, or None for `self.params`.

        Returns:
            (new state, step output).
        """
        p = self.params if params is None else params
        dtype = state.positions.dtype
        alive = state.alive
        live = alive[:, None]
        a_max = jnp.asarray(p.max_acceleration, dtype)
        u = jnp.where(live, jnp.clip(jnp.asarray(controls, dtype), -a_max, a_max), 0.0)
        applied = u + jnp.asarray(p.wind, dtype)
        if noise is not None:
            applied = applied + jnp.asarray(noise, dtype)
        dt = jnp.asarray(p.dt, dtype)
        w, v = rk4_step(state.positions, state.velocities, applied, dt,
                        jnp.asarray(p.drag, dtype), self.options.n_substeps)
        w = jnp.where(live, w, state.positions)  # drones that left stay where they stopped
        v = jnp.where(live, v, 0.0)
        step = state.step + 1
        v, flying, disabled, newly, goals, goal_velocities, events, version = (
            self._apply_events(p, state.events if self.has_events else self.fixed_events, w, v,
                               alive, state.disabled, step))
        obs, clearance, goal_distance = self._observe(p, w, v, flying | disabled, step, goals,
                                                      events)

        # Running cost: u is held over the step (exact); |v|^2 by the trapezoid rule.
        rate = 0.5 * jnp.sum(u * u, -1) + 0.25 * p.velocity_cost * (
            jnp.sum(state.velocities**2, -1) + jnp.sum(v * v, -1))
        cost = jnp.where(alive, rate * dt, 0.0).astype(dtype)
        collided = flying & (clearance < 0)
        crashed = collided if self.options.terminate_on_collision else jnp.zeros_like(collided)
        truncated = flying & (step >= p.max_steps)
        last = crashed | truncated
        terminal = (p.terminal_position_weight * jnp.sum((w - goals) ** 2, -1)
                    + p.terminal_velocity_weight * jnp.sum((v - goal_velocities) ** 2, -1))
        reward = (-p.control_weight * cost - p.collision_penalty * collided
                  - jnp.where(last, terminal, 0.0))
        reward = jnp.where(flying, reward, 0.0).astype(dtype)
        v = jnp.where(crashed[:, None], 0.0, v)  # a crashed drone stops where it is
        new_state = EnvState(positions=w, velocities=v, step=step, alive=flying & ~crashed,
                             running_cost=state.running_cost + cost, disabled=disabled,
                             goals=goals, goal_velocities=goal_velocities, version=version,
                             events=events)
        return new_state, StepOutput(obs=obs, reward=reward, clearance=clearance,
                                     collided=collided, goal_distance=goal_distance,
                                     terminated=crashed | newly, truncated=truncated,
                                     disabled=newly)

    def _apply_events(self, p: CoreParams, events: EventArrays, w: jax.Array, v: jax.Array,
                      alive: jax.Array, disabled: jax.Array, step: jax.Array) -> tuple:
        dtype = w.dtype
        return apply_events(events, w, v, alive, disabled, step,
                            jnp.asarray(p.goals, dtype), jnp.asarray(p.goal_velocities, dtype),
                            jnp.asarray(p.radius, dtype))

    def _observe(self, p: CoreParams, w: jax.Array, v: jax.Array, present: jax.Array,
                 step: jax.Array, goals: jax.Array,
                 events: EventArrays) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(observations float32 (M, obs_dim), clearances (M,), goal distances (M,)).

        `present` marks the drones that count as neighbours and obstacles for the others
        (live or disabled).
        """
        m, d, K = self.n_agents, self.dim, self.n_neighbours
        radius = jnp.asarray(p.radius, w.dtype)
        others = present[None, :] & ~jnp.eye(m, dtype=bool)  # (M, M): j is a present other
        pairs = jnp.where(others, pair_clearance_matrix(w, radius), jnp.inf)
        if events.geometry.n_obstacles:
            geometry, active = merged_obstacles(p.geometry, events, step)
            obstacle, direction = nearest_obstacle(w, geometry, radius, active)
        else:
            obstacle, direction = nearest_obstacle(w, p.geometry, radius)
        clearance = jnp.minimum(jnp.min(pairs, axis=-1), obstacle) if m > 1 else obstacle
        goal = goals
        t = step.astype(w.dtype) * jnp.asarray(p.dt, w.dtype)
        horizon = jnp.asarray(p.horizon, w.dtype)
        time_left = jnp.broadcast_to((horizon - t) / horizon, (m, 1))
        parts = [w, v, goal - w, time_left]
        k = min(K, m - 1)
        if k > 0:
            _, idx = jax.lax.top_k(-pairs, k)  # nearest first; +inf (absent) sorts last
            valid = jnp.take_along_axis(others, idx, axis=-1)[..., None]
            rel_w = jnp.where(valid, w[idx] - w[:, None, :], 0.0)
            rel_v = jnp.where(valid, v[idx] - v[:, None, :], 0.0)
            nbr = jnp.concatenate([rel_w, rel_v], axis=-1).reshape(m, 2 * d * k)
            parts.append(nbr)
        if K > k:
            parts.append(jnp.zeros((m, 2 * d * (K - k)), w.dtype))
        parts += [obstacle[:, None], direction]
        obs = jnp.concatenate(parts, axis=-1).astype(jnp.float32)
        obs = jnp.clip(obs, jnp.asarray(p.obs_low, jnp.float32),
                       jnp.asarray(p.obs_high, jnp.float32))
        return obs, clearance, jnp.sqrt(jnp.sum((w - goal) ** 2, -1))

    @classmethod
    def from_scenario(cls, scenario: Scenario, options: EnvOptions | None = None,
                      **kwargs: Any) -> SwarmCore:
        """A core for `scenario` with `options` and the option fields in `kwargs`."""
        return cls(scenario=scenario, options=resolve_options(options, **kwargs))
