"""Feasibility of any plan: clearances in continuous time, boundary conditions, open loop.

:func:`verify_plan` checks a :class:`~planners.plan.Plan` against its scenario with the
environment's own geometry and integrator (``tsymp_env.geometry``, ``tsymp_env.dynamics``):

- **Clearances** against the drones' true radius (``scenario.radius``; the margin the plan
  was computed with is ignored) of every pair, every obstacle and every wall. The plan's
  positions, linear in time between its samples, are resampled on ``n_times`` uniform
  times; between two samples a clearance can dip below both samples by at most the
  relative displacement over the interval / 2, so intervals are refined wherever that
  bound could hide a violation: pairs by the exact closest approach of the linearly
  interpolated relative motion (every interval), obstacles by a golden-section search of
  the clearance along the interval (exact: the distance to a circle, capsule or box is
  convex along a line), walls need none (their clearance is linear along a line).
- **Boundary conditions**: positions and velocities at t = 0 and T against the scenario's
  starts, goals, start and goal velocities.
- **Open loop**: the controls held piecewise constant on the plan's intervals (clipped to
  ``scenario.max_acceleration`` as the environment clips them), integrated with
  :func:`~tsymp_env.dynamics.rk4_step` and the scenario's drag from the scenario's start
  state, compared with the plan's positions; controls beyond the bound are flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from planners.plan import Plan
from tsymp_env.checks import check_choice, check_float, check_int
from tsymp_env.dynamics import rk4_step
from tsymp_env.geometry import obstacle_clearances, pair_clearances, wall_clearances
from tsymp_env.scenario import Box, Circle, Scenario, Segment

__all__ = ["KINDS", "ConstraintCheck", "Tolerances", "VerificationReport", "verify_plan"]

#: The kinds of constraint a report covers.
KINDS = ("pair", "obstacle", "wall", "start", "goal", "start_velocity", "goal_velocity",
         "open_loop", "control")
_ERRORS = ("start", "goal", "start_velocity", "goal_velocity", "open_loop", "control")
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0
_AXES = "xyz"


@dataclass(frozen=True, kw_only=True)
class Tolerances:
    """What counts as satisfied.

    Args:
        clearance: A clearance passes when >= -clearance (m).
        position: Largest distance of the plan's first/last position from the start/goal (m).
        velocity: Largest error of the plan's first/last velocity (m/s).
        open_loop: Largest distance of the open-loop flight from the plan's positions (m);
            half the evaluation's default goal tolerance (0.02).
        control: Largest excess of a control component over ``max_acceleration``.
    """

    clearance: float = 0.0
    position: float = 1e-3
    velocity: float = 1e-2
    open_loop: float = 1e-2
    control: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("clearance", "position", "velocity", "open_loop", "control"):
            check_float(f"Tolerances.{name}", getattr(self, name), minimum=0)


def _length(x: float) -> str:
    x = abs(x)
    if x < 0.01:
        return f"{x * 1e3:.1f} mm"
    return f"{x * 100:.1f} cm" if x < 1 else f"{x:.3g} m"


class ConstraintCheck(NamedTuple):
    """The worst value of one constraint (a pair, a drone and an obstacle, ...).

    Attributes:
        kind: One of :data:`KINDS`.
        value: Signed clearance (m; negative overlaps) for "pair", "obstacle", "wall";
            an error >= 0 (m or m/s) for the boundary and open-loop kinds; the largest
            control component minus ``max_acceleration`` for "control".
        time: When the value occurs (s).
        drones: (i, j) for a pair, (i,) otherwise.
        obstacle: Index into ``scenario.obstacles`` ("obstacle"); for "wall",
            2 axis + side (side 0 the low wall, 1 the high wall); else None.
        obstacle_type: "circle", "segment" or "box" ("obstacle"), "wall", else None.
        passed: Whether the value is within the tolerance.
    """

    kind: str
    value: float
    time: float
    drones: tuple[int, ...]
    obstacle: int | None
    obstacle_type: str | None
    passed: bool

    @property
    def slack(self) -> float:
        """Larger is better: the signed clearance, or minus the error of an error kind."""
        return -self.value if self.kind in _ERRORS else self.value

    def message(self) -> str:
        """A sentence for a user, e.g. ``drones 3 and 5 overlap by 2.1 mm at t = 4.27 s``."""
        at, i, v = f"at t = {self.time:.2f} s", self.drones[0], self.value
        if self.kind == "pair":
            j = self.drones[1]
            if v < 0:
                return f"drones {i} and {j} overlap by {_length(v)} {at}"
            return f"drones {i} and {j} are {_length(v)} apart at their closest, {at}"
        if self.kind in ("obstacle", "wall"):
            if self.kind == "obstacle":
                name = {"segment": "wall segment"}.get(self.obstacle_type, self.obstacle_type)
                what = f"{name} {self.obstacle}"
            else:
                axis, side = divmod(self.obstacle, 2)
                what = f"the {('low', 'high')[side]} {_AXES[axis]} wall of the room"
            if v < 0:
                return f"drone {i} is {_length(v)} inside {what} {at}"
            return f"drone {i} clears {what} by {_length(v)} at its closest, {at}"
        text = {"start": f"drone {i} starts {_length(v)} from its start",
                "goal": f"drone {i} ends {_length(v)} from its goal",
                "start_velocity": f"drone {i}'s velocity at t = 0 is off by {v:.3g} m/s",
                "goal_velocity": f"drone {i}'s velocity at T is off by {v:.3g} m/s",
                "open_loop": f"flown open loop, drone {i} drifts {_length(v)} from the "
                             f"planned positions (largest {at})",
                "control": (f"drone {i}'s control exceeds max_acceleration by {v:.3g} {at}"
                            if v > 0 else f"drone {i}'s controls stay {-v:.3g} below "
                                          f"max_acceleration (closest {at})")}
        return text[self.kind]


class VerificationReport(NamedTuple):
    """The verdict on a plan.

    Attributes:
        feasible: True when every check passed.
        checks: Every failed constraint (worst first within each kind), then the worst
            constraint of each kind that passed.
        n_times: Size of the uniform time grid.
        open_loop_terminal_error: Largest distance of the open-loop flight from the goals at T.
    """

    feasible: bool
    checks: tuple[ConstraintCheck, ...]
    n_times: int
    open_loop_terminal_error: float

    @property
    def failures(self) -> tuple[ConstraintCheck, ...]:
        """The failed checks."""
        return tuple(c for c in self.checks if not c.passed)

    def worst(self, kind: str) -> ConstraintCheck | None:
        """The worst check of `kind` (None when the scenario has no constraint of it)."""
        check_choice("kind", kind, KINDS)
        found = [c for c in self.checks if c.kind == kind]
        if not found:
            return None
        return min(found, key=lambda c: c.slack)

    def message(self, limit: int = 5) -> str:
        """One line per failure (at most `limit`), or that the plan is feasible."""
        failures = self.failures
        if not failures:
            return "feasible: every clearance, boundary condition and the open loop check pass"
        lines = [c.message() for c in failures[:limit]]
        if len(failures) > limit:
            lines.append(f"... and {len(failures) - limit} more")
        return "infeasible: " + "; ".join(lines)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary (for ``metrics.json``)."""
        return {"feasible": self.feasible, "n_times": self.n_times,
                "open_loop_terminal_error": self.open_loop_terminal_error,
                "failures": [c.message() for c in self.failures],
                "worst": {k: c._asdict() for k in KINDS if (c := self.worst(k)) is not None}}


def _resample(times: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation in time of values (K, ...) onto `grid`."""
    idx = np.clip(np.searchsorted(times, grid, side="right") - 1, 0, len(times) - 2)
    w = ((grid - times[idx]) / (times[idx + 1] - times[idx])).reshape(-1, *[1] * (values.ndim - 1))
    return values[idx] * (1 - w) + values[idx + 1] * w


@jax.jit
def _sampled(positions: jax.Array, geometry: Any, radius: float) -> tuple[jax.Array, ...]:
    def one(w: jax.Array) -> tuple[jax.Array, jax.Array]:
        return (obstacle_clearances(w, geometry, radius),
                wall_clearances(w, geometry.room, radius))

    return jax.lax.map(one, positions)


@jax.jit
def _pair_minima(positions: jax.Array, radius: float) -> tuple[jax.Array, jax.Array]:
    """Per pair, the least clearance over every interval's linear motion and where (k + s)."""
    m = positions.shape[1]
    i, j = np.triu_indices(m, 1)

    def interval(w0w1: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        w0, w1 = w0w1
        r0, dr = w0[i] - w0[j], (w1[i] - w1[j]) - (w0[i] - w0[j])
        dd = jnp.sum(dr * dr, -1)
        s = jnp.clip(-jnp.sum(r0 * dr, -1) / jnp.where(dd > 0, dd, 1.0), 0.0, 1.0)
        a = w0[i] + s[:, None] * (w1[i] - w0[i])
        b = w0[j] + s[:, None] * (w1[j] - w0[j])
        c = jax.vmap(lambda x, y: pair_clearances(jnp.stack([x, y]), radius)[0])(a, b)
        return c, s

    c, s = jax.lax.map(interval, (positions[:-1], positions[1:]), batch_size=25)  # (K - 1, P)
    k = jnp.argmin(c, axis=0)
    cols = jnp.arange(c.shape[1])
    return c[k, cols], k + s[k, cols]


@jax.jit
def _line_minima(p0: jax.Array, p1: jax.Array, column: jax.Array, geometry: Any,
                 radius: float) -> tuple[jax.Array, jax.Array]:
    """Least clearance to obstacle `column` along p0 -> p1 (convex: golden section)."""
    def f(s: jax.Array) -> jax.Array:
        points = p0 + s[:, None] * (p1 - p0)
        c = obstacle_clearances(points, geometry, radius)
        return jnp.take_along_axis(c, column[:, None], axis=1)[:, 0]

    def body(_: int, ab: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        a, b = ab
        x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
        left = f(x1) <= f(x2)
        return jnp.where(left, a, x1), jnp.where(left, x2, b)

    zero = jnp.zeros(p0.shape[0], p0.dtype)
    a, b = jax.lax.fori_loop(0, 48, body, (zero, zero + 1.0))
    s = jnp.stack([zero, zero + 1.0, 0.5 * (a + b)])
    values = jnp.stack([f(x) for x in s])
    best = jnp.argmin(values, axis=0)
    pick = jnp.arange(p0.shape[0])
    return values[best, pick], s[best, pick]


@jax.jit
def _open_loop(w0: jax.Array, v0: jax.Array, controls: jax.Array, dts: jax.Array,
               drag: float) -> jax.Array:
    def step(wv: tuple[jax.Array, jax.Array], ud: tuple[jax.Array, jax.Array]):
        w, v = rk4_step(wv[0], wv[1], ud[0], ud[1], drag)
        return (w, v), w

    _, ws = jax.lax.scan(step, (w0, v0), (controls, dts))
    return jnp.concatenate([w0[None], ws])


def _check_inputs(plan: Any, scenario: Any, n_times: Any, hold: str) -> tuple[Plan, Scenario]:
    if not isinstance(plan, Plan):
        raise TypeError(f"`plan` must be a planners.plan.Plan, got {type(plan).__name__}")
    if scenario is None:
        scenario = plan.scenario
    if not isinstance(scenario, Scenario):
        raise TypeError(f"`scenario` must be a Scenario or None, got {type(scenario).__name__}")
    n_times = check_int("n_times", n_times, minimum=3)
    if hold not in ("midpoint", "start"):
        raise ValueError(f"`hold` must be 'midpoint' or 'start', got {hold!r}")
    times = np.asarray(plan.times, np.float64)
    shape = (times.shape[0], scenario.n_agents, scenario.dim)
    if times.ndim != 1 or times.shape[0] < 2:
        raise ValueError(f"`plan.times` must have shape (K,) with K >= 2, got {times.shape}")
    for key in ("positions", "velocities", "controls"):
        value = np.asarray(getattr(plan, key), np.float64)
        if value.shape != shape:
            raise ValueError(f"`plan.{key}` must have shape {shape} for scenario "
                             f"{scenario.name!r}, got {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"`plan.{key}` holds non-finite values")
    if np.any(np.diff(times) <= 0) or abs(times[0]) > 1e-9 or abs(
            times[-1] - scenario.horizon) > 1e-6 * max(1.0, scenario.horizon):
        raise ValueError(f"`plan.times` must increase strictly from 0 to T = "
                         f"{scenario.horizon}, got [{times[0]}, ..., {times[-1]}]")
    return plan, scenario


def verify_plan(plan: Plan, scenario: Scenario | None = None, *, n_times: int = 1001,
                tolerance: Tolerances = Tolerances(), hold: str = "midpoint"
                ) -> VerificationReport:
    """Checks that `plan` solves `scenario` (see the module docstring for what is checked).

    Args:
        plan: The plan.
        scenario: The scenario to check against (default the plan's own, ``plan.scenario``).
        n_times: Points of the uniform time grid of the clearance check (>= 3).
        tolerance: What counts as satisfied.
        hold: The control held over each plan interval in the open-loop check: "midpoint"
            (the mean of its two end samples, as the replay policy samples) or "start".

    Returns:
        The verdict with every failure and the worst value of each kind.

    Raises:
        TypeError: If `plan` is not a Plan or `scenario` not a Scenario.
        ValueError: On a bad `n_times` or `hold`, or a plan whose shapes or times do not
            fit the scenario.
    """
    if not isinstance(tolerance, Tolerances):
        raise TypeError(f"`tolerance` must be a Tolerances, got {type(tolerance).__name__}")
    plan, scenario = _check_inputs(plan, scenario, n_times, hold)
    with jax.enable_x64(True):
        checks = (_clearance_checks(plan, scenario, int(n_times), tolerance)
                  + _boundary_checks(plan, scenario, tolerance))
        loop, terminal = _open_loop_checks(plan, scenario, tolerance, hold)
    checks += loop
    ordered = sorted((c for c in checks if not c.passed), key=lambda c: (
        KINDS.index(c.kind), c.slack))
    failed_kinds = {c.kind for c in ordered}
    for kind in KINDS:
        found = [c for c in checks if c.kind == kind and c.passed]
        if found and kind not in failed_kinds:
            ordered.append(min(found, key=lambda c: c.slack))
    return VerificationReport(feasible=not failed_kinds, checks=tuple(ordered),
                              n_times=int(n_times), open_loop_terminal_error=terminal)


def _clearance_checks(plan: Plan, scenario: Scenario, n_times: int,
                      tol: Tolerances) -> list[ConstraintCheck]:
    grid = np.linspace(0.0, scenario.horizon, n_times)
    dt = grid[1] - grid[0]
    w = _resample(np.asarray(plan.times, np.float64), np.asarray(plan.positions, np.float64),
                  grid)
    geometry, radius = scenario.geometry(), scenario.radius
    out: list[ConstraintCheck] = []
    if scenario.n_agents > 1:
        values, where = (np.asarray(a) for a in _pair_minima(jnp.asarray(w), radius))
        i, j = np.triu_indices(scenario.n_agents, 1)
        worst = int(np.argmin(values))
        for p in sorted(set(np.flatnonzero(values < -tol.clearance).tolist()) | {worst}):
            out.append(ConstraintCheck("pair", float(values[p]), float(where[p] * dt),
                                       (int(i[p]), int(j[p])), None, None,
                                       bool(values[p] >= -tol.clearance)))
    obstacles, walls = (np.asarray(a) for a in _sampled(jnp.asarray(w), geometry, radius))
    if obstacles.shape[-1]:
        out += _refined_obstacles(w, obstacles, grid, scenario, tol)
    if walls.shape[-1]:
        flat = walls.reshape(n_times, -1)
        k, col = np.argmin(flat, axis=0), np.arange(flat.shape[1])
        minima = flat[k, col]
        n_walls = walls.shape[-1]
        for c in sorted(set(np.flatnonzero(minima < -tol.clearance).tolist())
                        | {int(np.argmin(minima))}):
            d, col = divmod(c, n_walls)  # columns: low walls per axis, then high walls
            side, axis = divmod(col, scenario.dim)
            out.append(ConstraintCheck("wall", float(minima[c]), float(grid[k[c]]), (int(d),),
                                       int(2 * axis + side), "wall",
                                       bool(minima[c] >= -tol.clearance)))
    return out


def _refined_obstacles(w: np.ndarray, sampled: np.ndarray, grid: np.ndarray,
                       scenario: Scenario, tol: Tolerances) -> list[ConstraintCheck]:
    """Per (drone, obstacle): the least clearance, refined where an interval could hide it."""
    n_times, m, n_obs = sampled.shape
    step = np.linalg.norm(np.diff(w, axis=0), axis=-1)  # (K - 1, M)
    bound = np.minimum(sampled[:-1], sampled[1:]) - 0.5 * step[:, :, None]
    k0 = np.argmin(sampled, axis=0)  # (M, O)
    best = np.take_along_axis(sampled, k0[None], axis=0)[0]
    when = grid[k0]
    ks, ds, os = np.nonzero(bound < np.minimum(-tol.clearance, best[None]))
    if ks.size:
        n = max(64, 1 << int(ks.size - 1).bit_length())
        pad = np.arange(n) % ks.size
        values, s = _line_minima(jnp.asarray(w[ks[pad], ds[pad]]),
                                 jnp.asarray(w[ks[pad] + 1, ds[pad]]), jnp.asarray(os[pad]),
                                 scenario.geometry(), scenario.radius)
        values, s = np.asarray(values)[:ks.size], np.asarray(s)[:ks.size]
        key = ds * n_obs + os
        order = np.lexsort((values, key))  # per (drone, obstacle), its least value first
        first = order[np.r_[True, np.diff(key[order]) != 0]]
        better = values[first] < best[ds[first], os[first]]
        first = first[better]
        best[ds[first], os[first]] = values[first]
        when[ds[first], os[first]] = grid[ks[first]] + s[first] * (grid[1] - grid[0])
    order = _columns(scenario)
    flat = best.ravel()
    out = []
    for c in sorted(set(np.flatnonzero(flat < -tol.clearance).tolist()) | {int(np.argmin(flat))}):
        d, o = divmod(c, n_obs)
        index, kind = order[o]
        out.append(ConstraintCheck("obstacle", float(flat[c]), float(when[d, o]), (int(d),),
                                   index, kind, bool(flat[c] >= -tol.clearance)))
    return out


def _columns(scenario: Scenario) -> list[tuple[int, str]]:
    """(index in scenario.obstacles, type) of each column of `obstacle_clearances`."""
    return [(n, cls.__name__.lower()) for cls in (Circle, Segment, Box)
            for n, o in enumerate(scenario.obstacles) if isinstance(o, cls)]


def _boundary_checks(plan: Plan, scenario: Scenario, tol: Tolerances) -> list[ConstraintCheck]:
    pos, vel = np.asarray(plan.positions, np.float64), np.asarray(plan.velocities, np.float64)
    horizon = scenario.horizon
    rows = (("start", pos[0], scenario.starts, 0.0, tol.position),
            ("goal", pos[-1], scenario.goals, horizon, tol.position),
            ("start_velocity", vel[0], scenario.start_velocities, 0.0, tol.velocity),
            ("goal_velocity", vel[-1], scenario.goal_velocities, horizon, tol.velocity))
    out = []
    for kind, value, target, t, limit in rows:
        err = np.linalg.norm(value - target, axis=-1)
        for d in sorted(set(np.flatnonzero(err > limit).tolist()) | {int(np.argmax(err))}):
            out.append(ConstraintCheck(kind, float(err[d]), t, (int(d),), None, None,
                                       bool(err[d] <= limit)))
    return out


def _open_loop_checks(plan: Plan, scenario: Scenario, tol: Tolerances,
                      hold: str) -> tuple[list[ConstraintCheck], float]:
    times = np.asarray(plan.times, np.float64)
    u = np.asarray(plan.controls, np.float64)
    held = 0.5 * (u[:-1] + u[1:]) if hold == "midpoint" else u[:-1]
    a_max = scenario.max_acceleration
    excess = np.max(np.abs(u), axis=-1) - a_max  # (K, M)
    flown = np.asarray(_open_loop(jnp.asarray(scenario.starts),
                                  jnp.asarray(scenario.start_velocities),
                                  jnp.asarray(np.clip(held, -a_max, a_max)),
                                  jnp.asarray(np.diff(times)), scenario.drag))
    dev = np.linalg.norm(flown - np.asarray(plan.positions, np.float64), axis=-1)  # (K, M)
    terminal = float(np.max(np.linalg.norm(flown[-1] - scenario.goals, axis=-1)))
    out = []
    for kind, table, limit in (("open_loop", dev, tol.open_loop), ("control", excess,
                                                                    tol.control)):
        k, worst = np.argmax(table, axis=0), np.max(table, axis=0)
        for d in sorted(set(np.flatnonzero(worst > limit).tolist()) | {int(np.argmax(worst))}):
            out.append(ConstraintCheck(kind, float(worst[d]), float(times[k[d]]),
                                       (int(d),), None, None, bool(worst[d] <= limit)))
    return out, terminal
