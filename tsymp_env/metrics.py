"""Scores of a trajectory: cost, clearances, terminal error (one module for everything).

Planners, environment rollouts and RL agents are all scored by
:func:`trajectory_metrics`, so their numbers compare like with like.

Two costs are reported:

- ``cost``: as the published table computed it (``ORIGINAL_CODE.md`` section 6):
  positions linearly resampled on a 200-point uniform grid on [0, T], v and u
  by forward differences (u = v' + k v|v|), trapezoid of
  sum_i 1/2|u_i|^2 + 1/2 c|v_i|^2 over the 198 grid points where u exists. It reads
  about 2% below the true integral for smooth rest-to-rest paths.
- ``cost_true``: the same integrand with second-order central differences on the
  trajectory's own grid (an accurate estimate of the true integral for a fine grid).
- ``cost_control`` (when controls are given): trapezoid of the integrand with the
  given controls u, e.g. u = B^T p of a plan or the actions applied in a rollout.

Clearances are minima over every time of the grid; ``None`` in the result means
"no constraint of that kind" (JSON has no infinity).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from tsymp_env.geometry import agent_clearances, all_clearances
from tsymp_env.scenario import Scenario

__all__ = [
    "clearance_minima",
    "collision_steps",
    "control_cost",
    "finite_difference_cost",
    "published_cost",
    "running_cost_rate",
    "terminal_errors",
    "trajectory_metrics",
]


def running_cost_rate(controls: np.ndarray, velocities: np.ndarray,
                      velocity_cost: float) -> np.ndarray:
    """sum over drones of 1/2|u|^2 + 1/2 c|v|^2, shape (K,) for inputs (K, n_agents, dim)."""
    return 0.5 * np.sum(controls**2, axis=(-2, -1)) + 0.5 * velocity_cost * np.sum(
        velocities**2, axis=(-2, -1))


def _check_times(times: np.ndarray, positions: np.ndarray) -> None:
    if times.ndim != 1 or times.shape[0] != positions.shape[0] or times.shape[0] < 3:
        raise ValueError(f"`times` must have shape (K,) with K >= 3 matching `positions` "
                         f"{positions.shape}, got {times.shape}")
    if np.any(np.diff(times) <= 0):
        raise ValueError("`times` must be strictly increasing")


def published_cost(times: np.ndarray, positions: np.ndarray, drag: float,
                   velocity_cost: float = 0.0, n_grid: int = 200) -> float:
    """The running cost L as the published table computed it.

    Args:
        times: Shape (K,), increasing, from 0 to T.
        positions: Shape (K, n_agents, dim).
        drag: Drag coefficient k.
        velocity_cost: Weight c.
        n_grid: Resampling grid size (200 as published).
    """
    times, positions = np.asarray(times, np.float64), np.asarray(positions, np.float64)
    _check_times(times, positions)
    grid = np.linspace(times[0], times[-1], n_grid)
    flat = positions.reshape(len(times), -1)
    w = np.stack([np.interp(grid, times, flat[:, j]) for j in range(flat.shape[1])], axis=-1)
    w = w.reshape(n_grid, *positions.shape[1:])
    h = grid[1] - grid[0]
    v = np.diff(w, axis=0) / h
    u = np.diff(v, axis=0) / h + drag * v[:-1] * np.abs(v[:-1])
    rate = running_cost_rate(u, v[:-1], velocity_cost)
    return float(np.trapezoid(rate, dx=h))


def finite_difference_cost(times: np.ndarray, positions: np.ndarray, drag: float,
                           velocity_cost: float = 0.0) -> float:
    """Trapezoid of the running cost with second-order finite differences on the own grid."""
    times, positions = np.asarray(times, np.float64), np.asarray(positions, np.float64)
    _check_times(times, positions)
    v = np.gradient(positions, times, axis=0, edge_order=2)
    u = np.gradient(v, times, axis=0, edge_order=2) + drag * v * np.abs(v)
    return float(np.trapezoid(running_cost_rate(u, v, velocity_cost), times))


def control_cost(times: np.ndarray, controls: np.ndarray, velocities: np.ndarray,
                 velocity_cost: float = 0.0) -> float:
    """Trapezoid of sum 1/2|u|^2 + 1/2 c|v|^2 with the given controls, inputs (K, M, dim)."""
    times = np.asarray(times, np.float64)
    rate = running_cost_rate(np.asarray(controls, np.float64),
                             np.asarray(velocities, np.float64), velocity_cost)
    return float(np.trapezoid(rate, times))


@jax.jit
def _minima(positions: jax.Array, geometry: Any, radius: float) -> tuple[jax.Array, ...]:
    def one(w: jax.Array) -> tuple[jax.Array, ...]:
        c = all_clearances(w, geometry, radius)
        big = jnp.asarray(jnp.inf, w.dtype)
        return tuple(jnp.min(a) if a.size else big for a in c)

    return tuple(jnp.min(m) for m in jax.lax.map(one, positions))


def clearance_minima(scenario: Scenario, positions: np.ndarray,
                     geometry: Any = None) -> dict[str, float | None]:
    """Minimum pair, obstacle and wall clearance over all times.

    Args:
        scenario: Geometry and drone radius.
        positions: Shape (K, n_agents, dim).
        geometry: Used instead of ``scenario.geometry()`` when given (e.g. the same
            obstacles padded with far-away ones, so that one compilation serves
            several obstacle counts).

    Returns:
        ``min_pair_clearance`` (the paper's D), ``min_obstacle_clearance``,
        ``min_wall_clearance`` and ``min_clearance`` (the least of them); ``None``
        where there is no constraint of that kind.
    """
    positions = np.asarray(positions, np.float64)
    geometry = scenario.geometry() if geometry is None else geometry
    pair, obstacle, wall = (float(v) for v in _minima(jnp.asarray(positions), geometry,
                                                       scenario.radius))
    values = {"min_pair_clearance": pair, "min_obstacle_clearance": obstacle,
              "min_wall_clearance": wall}
    finite = [v for v in values.values() if np.isfinite(v)]
    values["min_clearance"] = min(finite) if finite else float("inf")
    return {k: (v if np.isfinite(v) else None) for k, v in values.items()}


@jax.jit
def _agent_clearances_over_time(positions: jax.Array, geometry: Any,
                                radius: float) -> jax.Array:
    return jax.vmap(lambda w: agent_clearances(w, geometry, radius))(positions)


def collision_steps(scenario: Scenario, positions: np.ndarray) -> int:
    """Number of (time, agent) samples with a negative clearance, positions (K, M, dim)."""
    # One module-level jitted function: compiled once per shape, not on every call.
    clearances = _agent_clearances_over_time(jnp.asarray(positions), scenario.geometry(),
                                             scenario.radius)
    return int(np.sum(np.asarray(clearances) < 0))


def terminal_errors(scenario: Scenario, final_positions: np.ndarray,
                    final_velocities: np.ndarray, *, goals: np.ndarray | None = None,
                    goal_velocities: np.ndarray | None = None,
                    agents: np.ndarray | None = None) -> dict[str, float | None]:
    """Largest distance to goal and largest goal-velocity error over the drones at T.

    Args:
        scenario: The scenario (its goals unless `goals` is given).
        final_positions: Shape (n_agents, dim).
        final_velocities: Shape (n_agents, dim).
        goals: The goals to measure against (e.g. the ones current at T after goal
            changes), shape (n_agents, dim); None for the scenario's.
        goal_velocities: The same for the goal velocities.
        agents: Which drones count, bool (n_agents,) (e.g. not the disabled ones); None
            for all. With none counted, both errors are None.
    """
    goals = scenario.goals if goals is None else np.asarray(goals)
    goal_velocities = (scenario.goal_velocities if goal_velocities is None
                       else np.asarray(goal_velocities))
    pos = np.linalg.norm(np.asarray(final_positions) - goals, axis=-1)
    vel = np.linalg.norm(np.asarray(final_velocities) - goal_velocities, axis=-1)
    if agents is not None:
        pos, vel = pos[np.asarray(agents, bool)], vel[np.asarray(agents, bool)]
        if not pos.size:
            return {"terminal_error": None, "terminal_velocity_error": None}
    return {"terminal_error": float(pos.max()), "terminal_velocity_error": float(vel.max())}


def trajectory_metrics(scenario: Scenario, times: np.ndarray, positions: np.ndarray,
                       velocities: np.ndarray | None = None,
                       controls: np.ndarray | None = None) -> dict[str, Any]:
    """Every score of one trajectory.

    Args:
        scenario: The scenario the trajectory solves.
        times: Shape (K,), from 0 to T.
        positions: Shape (K, n_agents, dim).
        velocities: Shape (K, n_agents, dim); finite differences of positions if None.
        controls: Shape (K, n_agents, dim) (optional); adds ``cost_control``.

    Returns:
        ``cost``, ``cost_true``, optionally ``cost_control``, the clearance minima,
        ``collision_steps``, ``terminal_error`` and ``terminal_velocity_error``.
    """
    times, positions = np.asarray(times, np.float64), np.asarray(positions, np.float64)
    _check_times(times, positions)
    if positions.shape[1:] != scenario.starts.shape:
        raise ValueError(f"`positions` must have shape (K, {scenario.n_agents}, {scenario.dim}) "
                         f"for scenario {scenario.name!r}, got {positions.shape}")
    if velocities is None:
        velocities = np.gradient(positions, times, axis=0, edge_order=2)
    k, c = scenario.drag, scenario.velocity_cost
    out: dict[str, Any] = {
        "cost": published_cost(times, positions, k, c),
        "cost_true": finite_difference_cost(times, positions, k, c),
    }
    if controls is not None:
        out["cost_control"] = control_cost(times, controls, velocities, c)
    out.update(clearance_minima(scenario, positions))
    out["collision_steps"] = collision_steps(scenario, positions)
    out.update(terminal_errors(scenario, positions[-1], np.asarray(velocities)[-1]))
    return out
