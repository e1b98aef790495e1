"""Warm starts of the IPOPT baseline: path guesses on its nodes, grid routes, earlier plans."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from planners.baselines.collocation.config import CollocationWarmStart
from planners.baselines.collocation.constraints import _rk4
from planners.guesses.grid import (
    grid_edges,
    grid_points,
    nearest_free,
    polyline_at,
    shortest_grid_paths,
)
from planners.guesses.paths import bump_paths, roundabout_paths
from planners.guesses.slots import slot_offsets
from planners.guesses.timing import rest_to_rest
from planners.plan import Plan
from tsymp_env.geometry import (
    obstacle_clearances,
    pair_clearance_matrix,
    static_clearances,
    wall_clearances,
)
from tsymp_env.scenario import Scenario

__all__ = ["grid_path_guess", "roundabout_guess", "slots_guess"]


def _paths_warm_start(scenario: Scenario, tau: np.ndarray, w: np.ndarray,
                      v: np.ndarray) -> CollocationWarmStart:
    """Node states of paths (K = N + 1 times) and the controls that fly them."""
    N, T, k = len(tau) - 1, scenario.horizon, scenario.drag
    x = np.concatenate([w.reshape(N + 1, -1), v.reshape(N + 1, -1)], axis=1)
    # The control that reproduces the next node's velocity (drag included) to first order.
    dt = T / N
    vel = x[:, x.shape[1] // 2:]
    u = np.diff(vel, axis=0) / dt + k * vel[:-1] * np.abs(vel[:-1])
    return CollocationWarmStart(times=tau * T, states=x, controls=u)


def roundabout_guess(scenario: Scenario, n_intervals: int, amplitude: float = 0.25,
                     seed: int = 0) -> CollocationWarmStart:
    """The "roundabout" initial guess: the cubic Hermite path of each drone, offset to its
    right by a sin^2(pi t / T) bump of `amplitude` x its straight-line distance.

    With `seed` > 0 each drone's amplitude is scaled by a factor drawn from U(0.5, 1.5).
    """
    tau = np.linspace(0.0, 1.0, n_intervals + 1)
    w, v = roundabout_paths(scenario.starts, scenario.goals, scenario.start_velocities,
                            scenario.goal_velocities, scenario.horizon, tau, amplitude, seed)
    return _paths_warm_start(scenario, tau, w, v)


def slots_guess(scenario: Scenario, n_intervals: int, margin: float = 0.0
                ) -> CollocationWarmStart:
    """The prioritised slot guess (:func:`planners.guesses.slot_offsets`, radius + `margin`)."""
    ends = (scenario.starts, scenario.goals, scenario.start_velocities, scenario.goal_velocities)
    offsets, _ = slot_offsets(*ends, scenario.horizon, scenario.geometry(),
                              scenario.radius + margin)
    tau = np.linspace(0.0, 1.0, n_intervals + 1)
    w, v = bump_paths(*ends, scenario.horizon, tau, offsets)
    return _paths_warm_start(scenario, tau, w, v)


_static_clearance_jit = jax.jit(static_clearances)


def _static_clearance(scenario: Scenario, points: np.ndarray, radius: float) -> np.ndarray:
    """Least obstacle and wall clearance of each point (geometry functions), shape (P,).
    Points are padded to a power of two so that few shapes are compiled."""
    n = len(points)
    size = 1 << max(8, (n - 1).bit_length())
    padded = np.concatenate([points, np.repeat(points[:1], size - n, axis=0)])
    return np.asarray(_static_clearance_jit(jnp.asarray(padded), scenario.geometry(),
                                            radius))[:n]


def grid_path_guess(scenario: Scenario, n_intervals: int, seed: int = 0,
                    cells: int | None = None) -> CollocationWarmStart:
    """A guess through cluttered space: per drone the shortest 8- (26-) connected path on a
    grid of free cells (:mod:`planners.guesses.grid`'s router; edge lengths randomised by
    `seed` > 0 to pick other corridors), shortcut where the straight segment stays free,
    flown along its arc length with the rest-to-rest profile 3 tau^2 - 2 tau^3
    (:func:`planners.guesses.polyline_at`). Pairs are ignored (added lazily)."""
    d, N, T = scenario.dim, n_intervals, scenario.horizon
    cells = cells or (90 if d == 2 else 28)
    ends = np.concatenate([scenario.starts, scenario.goals])
    if scenario.room is not None:
        lo, hi = scenario.room[:, 0], scenario.room[:, 1]
    else:
        g = scenario.geometry()
        corners = np.concatenate([ends, g.box_lows, g.box_highs, g.circle_centers])
        lo, hi = corners.min(0) - 1.0, corners.max(0) + 1.0
    spacing = float(max((hi - lo) / (cells - 1)))
    pts = grid_points([np.linspace(lo[a], hi[a], cells) for a in range(d)])
    radius = scenario.radius
    free = _static_clearance(scenario, pts, radius) > 0.5 * spacing
    rows, cols, weight = grid_edges((cells,) * d, free, spacing)
    if seed:
        weight = weight * np.random.default_rng(seed).uniform(1.0, 3.0, weight.shape)
    starts = [nearest_free(pts, free, p)[0] for p in scenario.starts]
    goals = [nearest_free(pts, free, p)[0] for p in scenario.goals]
    paths = shortest_grid_paths(len(pts), (rows, cols, weight), starts, goals)
    tau = np.linspace(0.0, 1.0, N + 1)
    s_of_t, _ = rest_to_rest(tau)
    w = np.empty((N + 1, scenario.n_agents, d))
    for i, path in enumerate(paths):
        if path is None:
            raise ValueError(f"no free path on the grid for drone {i} of {scenario.name!r}; "
                             f"try another `guess` or finer `cells`")
        poly = np.array([scenario.starts[i], *pts[path], scenario.goals[i]])
        poly = _shortcut(scenario, poly, radius, spacing)
        w[:, i] = polyline_at(poly, s_of_t)[0]
    v = np.gradient(w, tau * T, axis=0)
    v[[0, -1]] = scenario.start_velocities, scenario.goal_velocities
    return _paths_warm_start(scenario, tau, w, v)


def _shortcut(scenario: Scenario, poly: np.ndarray, radius: float, spacing: float
              ) -> np.ndarray:
    """Greedy shortcutting: from each kept vertex jump to the farthest visible one."""
    out, i = [poly[0]], 0
    while i < len(poly) - 1:
        later = poly[i + 1:]
        n = int(np.max(np.linalg.norm(later - poly[i], axis=1)) / (0.25 * spacing)) + 2
        frac = np.linspace(0.0, 1.0, n)[None, :, None]
        seg = poly[i][None, None] + frac * (later - poly[i])[:, None]  # (J, n, d)
        clear = _static_clearance(scenario, seg.reshape(-1, seg.shape[-1]), radius)
        visible = np.all(clear.reshape(len(later), n) > 0.25 * spacing, axis=1)
        visible[0] = True  # the next grid vertex is always reachable
        i = i + 1 + int(np.flatnonzero(visible)[-1])
        out.append(poly[i])
    return np.array(out)


def _adapt_warm_start(warm: CollocationWarmStart | Plan, scenario: Scenario,
                      n_intervals: int) -> CollocationWarmStart:
    """Resamples a previous solution to this grid (in t / T) and moves its ends onto the new
    boundary states linearly in time (a re-planning step starts from the current state)."""
    if isinstance(warm, Plan):
        times, pos, vel = (np.asarray(a, float) for a in (warm.times, warm.positions,
                                                          warm.velocities))
        states = np.concatenate([pos.reshape(len(times), -1), vel.reshape(len(times), -1)], 1)
        controls = np.asarray(warm.controls, float).reshape(len(times), -1)[:-1]
        warm = CollocationWarmStart(times=times, states=states, controls=controls)
    if not isinstance(warm, CollocationWarmStart):
        raise TypeError(f"`warm_start` must be a CollocationWarmStart, a Plan or None, "
                        f"got {type(warm).__name__}")
    n = scenario.state_dim
    if warm.states.shape[1:] != (n,):
        raise ValueError(f"`warm_start` has states of size {warm.states.shape[1:]}, the scenario "
                         f"needs ({n},) (n = 2 M dim)")
    src = (warm.times - warm.times[0]) / (warm.times[-1] - warm.times[0])
    tau = np.linspace(0.0, 1.0, n_intervals + 1)
    x = np.stack([np.interp(tau, src, warm.states[:, j]) for j in range(n)], axis=1)
    x0 = np.concatenate([scenario.starts.ravel(), scenario.start_velocities.ravel()])
    xT = np.concatenate([scenario.goals.ravel(), scenario.goal_velocities.ravel()])
    x = x + (1 - tau)[:, None] * (x0 - x[0]) + tau[:, None] * (xT - x[-1])
    mid = 0.5 * (tau[:-1] + tau[1:])
    idx = np.clip(np.searchsorted(src, mid, side="right") - 1, 0, len(warm.controls) - 1)
    return CollocationWarmStart(times=tau * scenario.horizon, states=x,
                                controls=np.asarray(warm.controls, float)[idx])


# ---------------------------------------------------------------- grid checks (geometry)
@jax.jit
def _grid_clearances(positions: jax.Array, geometry: Any,
                     radius: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Pair matrices (K, M, M), obstacle (K, M, O) and wall (K, M, 2 dim) clearances."""
    pairs = jax.vmap(lambda w: pair_clearance_matrix(w, radius))(positions)
    obst = jax.vmap(lambda w: obstacle_clearances(w, geometry, radius))(positions)
    walls = jax.vmap(lambda w: wall_clearances(w, geometry.room, radius))(positions)
    return pairs, obst, walls


def _held_control_states(scenario: Scenario, X: np.ndarray, U: np.ndarray, times: np.ndarray,
              substeps: int) -> np.ndarray:
    """States at `times` by RK4 from the interval's node under its held control, (K, n)."""
    N = U.shape[0]
    dt = scenario.horizon / N
    k = np.clip(np.floor(times / dt + 1e-9).astype(int), 0, N - 1)
    h = times - k * dt
    half = X.shape[1] // 2
    states = _rk4(X[k].T, U[k].T, h, scenario.drag, half, substeps, np.abs).T
    at_node = np.isclose(h, 0.0, atol=1e-12 * scenario.horizon)
    states[at_node] = X[k[at_node]]
    states[-1] = X[-1] if np.isclose(times[-1], scenario.horizon) else states[-1]
    return states


# ---------------------------------------------------------------- the transcription
