"""Grid routes: shortest paths through the free space of a scenario, smoothed and timed.

1. :func:`grid_routes`: for each drone a shortest path on a grid of the free space (cells
   whose clearance to every obstacle and wall is >= `margin`), with a cost that prefers
   the middle of corridors and, for later drones, cells away from the routes already taken;
   :func:`best_routes` tries the routing orders and keeps the cheapest timed routes;
2. :func:`smooth_route`: Laplacian smoothing that never moves a point into an obstacle;
3. :func:`route_states`: the routes timed by the rest-to-rest cubic of arc length.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planners.problem import ControlProblem
from tsymp_env.geometry import static_clearances

__all__ = ["best_routes", "grid_routes", "route_cost", "route_states", "smooth_route"]

_static_clearances = jax.jit(static_clearances)


def _free_clearance(points: np.ndarray, problem: ControlProblem) -> np.ndarray:
    """Smallest obstacle/wall clearance of each point (shape (N, dim) -> (N,))."""
    return np.asarray(_static_clearances(jnp.asarray(points), problem.geometry, problem.radius))


def grid_routes(problem: ControlProblem, *, margin: float = 0.01, cell: float = 0.01,
                centre_weight: float = 2.0, avoid_weight: float = 20.0,
                avoid_radius: float = 0.05, order: list[int] | None = None
                ) -> list[np.ndarray]:
    """A shortest grid path from every drone's start to its goal.

    Args:
        problem: A 2-D control problem with a room (its radius, geometry, x0, xT).
        margin: Clearance kept on top of the drone radius (cells closer are blocked).
        cell: Grid spacing.
        centre_weight: Extra cost per unit length, scaled by exp(-clearance / 0.02),
            that keeps routes off the walls.
        avoid_weight: Extra cost per unit length of cells within `avoid_radius` of an
            earlier drone's route.
        avoid_radius: See `avoid_weight`.
        order: The order in which the drones are routed (default 0, 1, ...).

    Returns:
        One polyline per drone, shape (k_i, 2), from its start to its goal.

    Raises:
        ValueError: If the problem is not 2-D with a room, or a drone's start or goal
            cannot be joined on the grid (try a smaller `margin` or `cell`).
    """
    if problem.dim != 2 or problem.geometry.room is None:
        raise ValueError(f"initial guess 'routes' needs a 2-D problem with a room (walls), "
                         f"got dim {problem.dim} and room {problem.geometry.room!r}")
    if not (cell > 0 and margin >= 0):
        raise ValueError(f"`cell` must be > 0 and `margin` >= 0, got {cell!r}, {margin!r}")
    room = np.asarray(problem.geometry.room, np.float64)
    lo, hi = room[:, 0] + problem.radius, room[:, 1] - problem.radius
    nx, ny = (np.floor((hi - lo) / cell).astype(int) + 1)
    xs, ys = lo[0] + cell * np.arange(nx), lo[1] + cell * np.arange(ny)
    pts = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    clear = _free_clearance(pts, problem)
    free = clear >= margin
    idx = np.arange(nx * ny).reshape(nx, ny)
    steps = [(1, 0), (0, 1), (1, 1), (1, -1)]
    rows, cols, lengths = [], [], []
    for dx, dy in steps:
        x0, x1, y0, y1 = max(0, -dx), nx - max(0, dx), max(0, -dy), ny - max(0, dy)
        a, b = idx[x0:x1, y0:y1], idx[x0 + dx: x1 + dx, y0 + dy: y1 + dy]
        a, b = a.ravel(), b.ravel()
        ok = free[a] & free[b]
        rows.append(a[ok]), cols.append(b[ok])
        lengths.append(np.full(ok.sum(), cell * np.hypot(dx, dy)))
    rows, cols, lengths = map(np.concatenate, (rows, cols, lengths))
    cell_cost = 1.0 + centre_weight * np.exp(-np.maximum(clear, 0.0) / 0.02)
    routes: dict[int, np.ndarray] = {}
    near = np.zeros(nx * ny)
    starts = np.asarray(problem.positions(problem.x0))
    goals = np.asarray(problem.positions(problem.xT))
    order = list(range(problem.n_agents)) if order is None else [int(i) for i in order]
    if sorted(order) != list(range(problem.n_agents)):
        raise ValueError(f"`order` must be a permutation of 0..{problem.n_agents - 1}, "
                         f"got {order!r}")
    for i in order:
        weight = cell_cost + avoid_weight * near
        w = lengths * 0.5 * (weight[rows] + weight[cols])
        graph = coo_matrix((np.concatenate([w, w]), (np.concatenate([rows, cols]),
                                                     np.concatenate([cols, rows]))),
                           shape=(nx * ny, nx * ny)).tocsr()
        start, goal = starts[i], goals[i]
        # The ends may sit closer to a wall than `margin` (the maze's corners are 5 mm
        # from the room walls): join them to the nearest free cell within reach.
        ds = np.where(free, np.linalg.norm(pts - start, axis=1), np.inf)
        dg = np.where(free, np.linalg.norm(pts - goal, axis=1), np.inf)
        s, g = int(np.argmin(ds)), int(np.argmin(dg))
        reach = margin + 2.0 * cell
        dist, pred = dijkstra(graph, indices=s, return_predecessors=True)
        if ds[s] > reach or dg[g] > reach or not np.isfinite(dist[g]):
            raise ValueError(f"drone {i}: no grid path from {start.tolist()} to {goal.tolist()} "
                             f"with margin {margin!r} and cell {cell!r}; lower them")
        path = [g]
        while path[-1] != s:
            path.append(int(pred[path[-1]]))
        route = np.concatenate([start[None], pts[path[::-1]], goal[None]])
        routes[i] = route
        d = np.min(np.linalg.norm(pts[:, None] - route[None, ::2], axis=-1), axis=1)
        near = np.maximum(near, (d < avoid_radius).astype(np.float64))
    return [routes[i] for i in range(problem.n_agents)]


def _resample(route: np.ndarray, n: int) -> np.ndarray:
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-12])
    s, route = s[keep], route[keep]
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, route[:, k]) for k in range(route.shape[1])], axis=-1)


def smooth_route(route: np.ndarray, problem: ControlProblem, *, margin: float = 0.005,
                 n_points: int = 200, iterations: int = 300) -> np.ndarray:
    """A smoothed copy of `route` (ends fixed) that keeps every point's clearance >= margin.

    Args:
        route: Polyline, shape (k, 2).
        problem: The problem whose obstacles and walls (with its radius) the route avoids.
        margin: Clearance on top of the drone radius a point may not go below.
        n_points: Points of the (arc-length resampled) output.
        iterations: Laplacian smoothing sweeps (a point's move is undone if it would
            break `margin`).
    """
    r = _resample(np.asarray(route, np.float64), n_points)
    for _ in range(iterations):
        new = r.copy()
        new[1:-1] = 0.5 * r[1:-1] + 0.25 * (r[:-2] + r[2:])
        ok = _free_clearance(new, problem) >= margin
        ok[[0, -1]] = True
        r = np.where(ok[:, None], new, r)
        r = _resample(r, n_points)
    return r


def route_states(routes: list[np.ndarray], times: np.ndarray, horizon: float) -> np.ndarray:
    """States x = (positions, velocities), shape (N, 2 M d), moving along `routes`.

    Every drone covers its route's arc length S as S (3 tau^2 - 2 tau^3), tau = t / T:
    at rest at both ends.
    """
    tau = np.asarray(times, np.float64) / horizon
    frac, dfrac = 3 * tau**2 - 2 * tau**3, (6 * tau - 6 * tau**2) / horizon
    pos, vel = [], []
    for route in routes:
        seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        target = frac * s[-1]
        k = np.clip(np.searchsorted(s, target, side="right") - 1, 0, len(seg) - 1)
        a = np.clip((target - s[k]) / np.maximum(seg[k], 1e-12), 0.0, 1.0)
        pos.append(route[k] + a[:, None] * (route[k + 1] - route[k]))
        tangent = (route[k + 1] - route[k]) / np.maximum(seg[k], 1e-12)[:, None]
        vel.append(tangent * (dfrac * s[-1])[:, None])
    n = len(times)
    return np.concatenate([np.stack(pos, 1).reshape(n, -1), np.stack(vel, 1).reshape(n, -1)],
                          axis=-1)


def route_cost(routes: list[np.ndarray], horizon: float, n_times: int = 1001) -> float:
    """Control cost int 1/2 sum_i |w_i''|^2 dt of `routes` timed as in :func:`route_states`.

    A cheap score of a set of routes before any training (finite differences on
    `n_times` uniform times): it grows with length and with every sharp turn.
    """
    t = np.linspace(0.0, horizon, n_times)
    x = route_states(routes, t, horizon)
    w = x[:, : x.shape[1] // 2].reshape(n_times, len(routes), -1)
    u = np.gradient(np.gradient(w, t, axis=0), t, axis=0)
    return float(np.trapezoid(0.5 * np.sum(u**2, axis=(1, 2)), t))


def best_routes(problem: ControlProblem, *, margin: float = 0.01, max_orders: int = 24,
                **grid_options: Any) -> list[np.ndarray]:
    """Smoothed routes of the routing order with the least :func:`route_cost`.

    Which drone is routed first decides which corridors the later ones avoid, so the
    orders give different homotopy classes (measured on the maze: the route cost of the
    24 orders falls in clusters 0.31, 0.34, 0.93 and 1.57, and training from the best
    cluster ended 10% cheaper than from the order 0, 1, 2, 3). Every permutation is
    tried when there are at most `max_orders` of them, else only the order 0, 1, ....

    Args:
        problem: See :func:`grid_routes`.
        margin: See :func:`grid_routes`.
        max_orders: Most routing orders to try.
        **grid_options: Passed to :func:`grid_routes`.
    """
    m = problem.n_agents
    orders = (list(itertools.permutations(range(m))) if math.factorial(m) <= max_orders
              else [tuple(range(m))])
    best, best_cost = None, np.inf
    for order in orders:
        raw = grid_routes(problem, margin=margin, order=list(order), **grid_options)
        cost = route_cost([smooth_route(r, problem, iterations=60) for r in raw],
                          problem.horizon)
        if cost < best_cost:
            best, best_cost = raw, cost
    return [smooth_route(r, problem) for r in best]
