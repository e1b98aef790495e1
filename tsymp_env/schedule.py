"""Event schedules as fixed-shape arrays for the pure core, and seeded random events.

:class:`EventArrays` is a schedule compiled for :class:`~tsymp_env.core.SwarmCore`: a
pytree of arrays whose shapes depend only on how many events of each kind there are,
so one compilation serves every episode with the same counts. Event obstacles sit in
their own :class:`~tsymp_env.geometry.Geometry` from the start, each with the step at
which it appears, and are masked before it; goal changes are rows (step, agent, goal,
goal velocity); failures are one step per drone. A time t becomes the first step k with
``k * dt >= t - 1e-9``; :data:`NEVER` marks an event that does not fire.

:class:`RandomEvents` draws pop-up obstacles ahead of the drones on their straight
start-goal paths, goal changes to free points of the room and failures from a PRNG key
(pure, so it runs under ``jax.vmap`` in the batched core).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsymp_env.events import FIRE_TOLERANCE, AddObstacle, Disable, SetGoal
from tsymp_env.geometry import (
    Geometry,
    circle_clearances,
    obstacle_clearances,
    static_clearances,
)
from tsymp_env.scenario import Box, Circle, Scenario, Segment

__all__ = ["NEVER", "EventArrays", "RandomEvents", "apply_events", "compile_events",
           "current_goals", "events_from_arrays", "fire_step", "fired_count",
           "merged_obstacles", "obstacle_events"]

#: Fire step of an event that never fires (beyond any episode).
NEVER = 2**30
_KINDS = (Circle, Segment, Box)


class EventArrays(NamedTuple):
    """A schedule as arrays (a pytree; see the module docstring).

    Attributes:
        geometry: The event obstacles (no room), kinds as in `Geometry`.
        circle_steps: Step at which each event circle appears, int32 (n_circles,).
        segment_steps: The same for the segments, int32 (n_segments,).
        box_steps: The same for the boxes, int32 (n_boxes,).
        goal_steps: Step of each goal change, int32 (n_goal_changes,).
        goal_agents: Drone of each goal change, int32 (n_goal_changes,).
        goals: New goal of each change, shape (n_goal_changes, dim).
        goal_velocities: New goal velocity of each change, shape (n_goal_changes, dim).
        disable_steps: Step at which each drone fails (`NEVER`: never), int32 (n_agents,).
    """

    geometry: Geometry
    circle_steps: Any
    segment_steps: Any
    box_steps: Any
    goal_steps: Any
    goal_agents: Any
    goals: Any
    goal_velocities: Any
    disable_steps: Any

    @property
    def obstacle_steps(self) -> tuple[Any, Any, Any]:
        return self.circle_steps, self.segment_steps, self.box_steps


def fire_step(time: float, dt: float) -> int:
    """The first step k with ``k * dt >= time - 1e-9``."""
    k = max(0, math.floor(time / dt))
    while k * dt < time - FIRE_TOLERANCE:
        k += 1
    while k > 0 and (k - 1) * dt >= time - FIRE_TOLERANCE:
        k -= 1
    return k


def compile_events(events: tuple, scenario: Scenario, dt: float, *,
                   extra_circles: int = 0, extra_goals: int = 0) -> EventArrays:
    """`events` as numpy arrays, with room for `extra_circles` and `extra_goals` rows.

    The extra rows (for random events drawn later) never fire until filled.
    """
    m, d = scenario.n_agents, scenario.dim
    obstacles = [e for e in events if isinstance(e, AddObstacle)]
    by_kind = [[e for e in obstacles if isinstance(e.obstacle, k)] for k in _KINDS]
    placeholder = [Circle(center=np.zeros(d), radius=1.0)] * extra_circles
    geometry = Geometry.from_obstacles([e.obstacle for kind in by_kind for e in kind]
                                       + placeholder, None, d)
    steps = [np.array([fire_step(e.time, dt) for e in kind], np.int32).reshape(-1)
             for kind in by_kind]
    steps[0] = np.concatenate([steps[0], np.full(extra_circles, NEVER, np.int32)])
    goals = [e for e in events if isinstance(e, SetGoal)]
    disable = np.full(m, NEVER, np.int32)
    for e in events:
        if isinstance(e, Disable):
            disable[e.agent] = min(disable[e.agent], fire_step(e.time, dt))
    rows = np.zeros((len(goals) + extra_goals, d))
    return EventArrays(
        geometry=geometry, circle_steps=steps[0], segment_steps=steps[1], box_steps=steps[2],
        goal_steps=np.array([fire_step(e.time, dt) for e in goals] + [NEVER] * extra_goals,
                            np.int32),
        goal_agents=np.array([e.agent for e in goals] + [0] * extra_goals, np.int32),
        goals=np.concatenate([np.array([e.goal for e in goals]).reshape(-1, d), rows])[
            :len(goals) + extra_goals],
        goal_velocities=np.concatenate(
            [np.array([e.goal_velocity for e in goals]).reshape(-1, d), rows])[
            :len(goals) + extra_goals],
        disable_steps=disable)


def obstacle_events(events: tuple) -> list[AddObstacle]:
    """The obstacle events in the column order of `compile_events` (circles, segments, boxes)."""
    return [e for k in _KINDS for e in events
            if isinstance(e, AddObstacle) and isinstance(e.obstacle, k)]


def current_goals(events: EventArrays, goals: jax.Array, goal_velocities: jax.Array,
                  step: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Each drone's goal and goal velocity after the changes fired by `step`, (M, dim).

    The latest change by step (then by row) wins; without changes, the inputs unchanged.
    """
    n = events.goal_steps.shape[0]
    if n == 0:
        return goals, goal_velocities
    m = goals.shape[0]
    fired = events.goal_steps <= step  # (G,)
    mine = fired[None, :] & (events.goal_agents[None, :] == jnp.arange(m)[:, None])  # (M, G)
    # The latest fired change wins: rank by step, then by row.
    rank = jnp.where(mine, (jnp.minimum(events.goal_steps, step) * n + jnp.arange(n))[None, :],
                     -1)
    best = jnp.argmax(rank, axis=-1)
    has = jnp.any(mine, axis=-1)[:, None]
    new_g = jnp.asarray(events.goals, goals.dtype)[best]
    new_v = jnp.asarray(events.goal_velocities, goals.dtype)[best]
    return jnp.where(has, new_g, goals), jnp.where(has, new_v, goal_velocities)


def fired_count(events: EventArrays, step: jax.Array) -> jax.Array:
    """Events fired by `step` (the world's version), int32 scalar."""
    parts = [*events.obstacle_steps, events.goal_steps, events.disable_steps]
    return sum(jnp.sum(s <= step).astype(jnp.int32) for s in parts)


def merged_obstacles(static: Geometry, events: EventArrays,
                     step: jax.Array) -> tuple[Geometry, jax.Array]:
    """Static and event obstacles in one geometry, and which columns are present, bool."""
    ev = events.geometry
    merged = Geometry(*(jnp.concatenate([jnp.asarray(a), jnp.asarray(b, jnp.asarray(a).dtype)])
                        for a, b in zip(static[:7], ev[:7])), room=static.room)
    active = jnp.concatenate([
        jnp.ones(static.circle_radii.shape[0], bool), events.circle_steps <= step,
        jnp.ones(static.segment_half_widths.shape[0], bool), events.segment_steps <= step,
        jnp.ones(static.box_lows.shape[0], bool), events.box_steps <= step])
    return merged, active


def apply_events(events: EventArrays, w: jax.Array, v: jax.Array, alive: jax.Array,
                 disabled: jax.Array, step: jax.Array, goals: jax.Array,
                 goal_velocities: jax.Array, radius: jax.Array) -> tuple:
    """The events of `step` applied to a state after its physics (pure).

    Args:
        events: The episode's schedule.
        w: Positions after the step's physics, shape (M, dim).
        v: Velocities after the step's physics, shape (M, dim).
        alive: Drones that flew the step, bool (M,).
        disabled: Drones disabled before, bool (M,).
        step: The step's index.
        goals: The scenario's goals, shape (M, dim).
        goal_velocities: The scenario's goal velocities, shape (M, dim).
        radius: Drone radius.

    Returns:
        (v with the newly disabled drones stopped, still flying, disabled, newly disabled,
        current goals, current goal velocities, `events` with the obstacles that would
        appear on a present drone dropped, version).
    """
    newly = alive & (events.disable_steps <= step)
    v = jnp.where(newly[:, None], 0.0, v)
    flying, disabled = alive & ~newly, disabled | newly
    goals, goal_velocities = current_goals(events, goals, goal_velocities, step)
    if events.geometry.n_obstacles:  # drop an obstacle that would appear on a drone
        present = flying | disabled
        geometry = jax.tree.map(lambda a: jnp.asarray(a, w.dtype), events.geometry)
        c = obstacle_clearances(w, geometry, radius)  # (M, n_event_obstacles)
        hit = jnp.any(present[:, None] & (c < 0), axis=0)
        steps = jnp.concatenate([jnp.asarray(s) for s in events.obstacle_steps])
        steps = jnp.where((steps == step) & hit, NEVER, steps)
        n_c, n_s = events.circle_steps.shape[0], events.segment_steps.shape[0]
        events = events._replace(circle_steps=steps[:n_c], segment_steps=steps[n_c:n_c + n_s],
                                 box_steps=steps[n_c + n_s:])
    return (v, flying, disabled, newly, goals, goal_velocities, events,
            fired_count(events, step))


def events_from_arrays(arrays: Any, dt: float, first_circle: int,
                       first_goal: int) -> tuple:
    """The random events of a drawn schedule (rows from `first_circle`, `first_goal`)."""
    out: list = []
    steps = np.asarray(arrays.circle_steps)
    centers, radii = (np.asarray(a, np.float64) for a in (arrays.geometry.circle_centers,
                                                           arrays.geometry.circle_radii))
    for k in range(first_circle, steps.shape[0]):
        if steps[k] < NEVER:
            out.append(AddObstacle(time=float(steps[k]) * dt,
                                   obstacle=Circle(center=centers[k], radius=float(radii[k]))))
    g_steps = np.asarray(arrays.goal_steps)
    for k in range(first_goal, g_steps.shape[0]):
        if g_steps[k] < NEVER:
            out.append(SetGoal(time=float(g_steps[k]) * dt,
                               agent=int(np.asarray(arrays.goal_agents)[k]),
                               goal=np.asarray(arrays.goals, np.float64)[k],
                               goal_velocity=np.asarray(arrays.goal_velocities, np.float64)[k]))
    return tuple(out)


@dataclass(frozen=True, kw_only=True, eq=False)
class RandomEvents:
    """Seeded random events of a scenario (static configuration; `draw` is pure).

    Args:
        scenario: The scenario.
        dt: Step length.
        n_steps: Steps to the horizon.
        obstacles: Pop-up circles to draw.
        goal_changes: Goal changes to draw.
        failures: Drones to disable (distinct drones), <= n_agents.
        window: (first, last) fraction of the horizon in which the events fire.
        obstacle_radius: Radius of the pop-up circles.
        candidates: Draws per event; the first valid one is kept, none valid: dropped.
    """

    scenario: Scenario
    dt: float
    n_steps: int
    obstacles: int
    goal_changes: int
    failures: int
    window: tuple[float, float]
    obstacle_radius: float
    candidates: int = 16

    @property
    def any(self) -> bool:
        return bool(self.obstacles or self.goal_changes or self.failures)

    def _steps(self, key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
        lo = max(0, math.ceil(self.window[0] * self.n_steps))
        hi = max(lo, math.floor(self.window[1] * self.n_steps))
        return jax.random.randint(key, shape, lo, hi + 1).astype(jnp.int32)

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        s = self.scenario
        if s.room is not None:
            return s.room[:, 0] + 2 * s.radius, s.room[:, 1] - 2 * s.radius
        pts = np.concatenate([s.starts, s.goals])
        return pts.min(0), pts.max(0)

    def draw(self, key: jax.Array, fixed: EventArrays) -> EventArrays:
        """`fixed` with its placeholder rows filled by a random draw from `key`."""
        s, c = self.scenario, self.candidates
        m, d, r = s.n_agents, s.dim, s.radius
        dtype = jnp.asarray(fixed.geometry.circle_radii).dtype
        k_obs, k_goal, k_fail = jax.random.split(key, 3)
        starts, goals = jnp.asarray(s.starts, dtype), jnp.asarray(s.goals, dtype)
        static = s.geometry()
        out = fixed
        if self.obstacles:
            n = self.obstacles
            ka, ks, kf, kd, kr = jax.random.split(k_obs, 5)
            agent = jax.random.randint(ka, (n, c), 0, m)
            step = self._steps(ks, (n, c))
            frac = step.astype(dtype) / self.n_steps
            ahead = jnp.clip(frac + jax.random.uniform(kf, (n, c), dtype, 0.1, 0.3), 0.0, 1.0)
            path = starts[agent] + ahead[..., None] * (goals[agent] - starts[agent])
            offset = jax.random.normal(kd, (n, c, d), dtype)
            offset = offset / jnp.maximum(jnp.linalg.norm(offset, axis=-1, keepdims=True), 1e-12)
            offset = offset * self.obstacle_radius * jax.random.uniform(kr, (n, c, 1), dtype)
            center = path + offset
            # Nominal positions of every drone at the appearance: straight lines in time.
            nominal = starts + frac[..., None, None] * (goals - starts)  # (n, c, M, d)
            points = jnp.concatenate([nominal, jnp.broadcast_to(
                jnp.concatenate([starts, goals]), (n, c, 2 * m, d))], axis=2)
            radius = jnp.full((1,), self.obstacle_radius, dtype)
            gap = jax.vmap(jax.vmap(lambda p, o: circle_clearances(p, o[None], radius, r)[:, 0]))(
                points, center)
            ok = jnp.all(gap > 2 * r, axis=-1)  # (n, c)
            first = jnp.argmax(ok, axis=-1)
            pick = jnp.take_along_axis(center, first[:, None, None], axis=1)[:, 0]
            steps = jnp.where(jnp.any(ok, -1), jnp.take_along_axis(step, first[:, None], 1)[:, 0],
                              NEVER)
            j = fixed.circle_steps.shape[0] - n
            g = fixed.geometry
            out = out._replace(
                geometry=g._replace(
                    circle_centers=jnp.asarray(g.circle_centers, dtype).at[j:].set(pick),
                    circle_radii=jnp.asarray(g.circle_radii, dtype).at[j:].set(
                        self.obstacle_radius)),
                circle_steps=jnp.asarray(fixed.circle_steps).at[j:].set(steps))
        if self.goal_changes:
            n = self.goal_changes
            ka, ks, kp = jax.random.split(k_goal, 3)
            agent = jax.random.randint(ka, (n,), 0, m)
            step = self._steps(ks, (n,))
            lo, hi = (jnp.asarray(b, dtype) for b in self._box())
            cand = jax.random.uniform(kp, (n, c, d), dtype, lo, hi)
            free = static_clearances(cand.reshape(-1, d), static, r).reshape(n, c) > r
            others = jnp.arange(m)[None, :] != agent[:, None]  # (n, M)
            dist = jnp.linalg.norm(cand[:, :, None, :] - goals[None, None], axis=-1)  # (n, c, M)
            apart = jnp.all((dist > 4 * r) | ~others[:, None, :], axis=-1)
            ok = free & apart
            first = jnp.argmax(ok, axis=-1)
            pick = jnp.take_along_axis(cand, first[:, None, None], axis=1)[:, 0]
            j = fixed.goal_steps.shape[0] - n
            out = out._replace(
                goal_steps=jnp.asarray(fixed.goal_steps).at[j:].set(
                    jnp.where(jnp.any(ok, -1), step, NEVER)),
                goal_agents=jnp.asarray(fixed.goal_agents).at[j:].set(agent),
                goals=jnp.asarray(fixed.goals, dtype).at[j:].set(pick),
                goal_velocities=jnp.asarray(fixed.goal_velocities, dtype))
        if self.failures:
            kp, ks = jax.random.split(k_fail)
            agents = jax.random.permutation(kp, m)[:self.failures]
            steps = self._steps(ks, (self.failures,))
            current = jnp.asarray(fixed.disable_steps)
            out = out._replace(disable_steps=current.at[agents].min(steps))
        return out
