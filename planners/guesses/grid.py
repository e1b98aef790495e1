"""Grid routes: shortest paths through the free space of a scenario, smoothed and timed.

One grid router for 2-D and 3-D serves both planners' grid guesses:

- :func:`grid_points`, :func:`grid_edges`, :func:`nearest_free` and
  :func:`shortest_grid_paths`: the grid (its points, its 8- or 26-connected edges
  between free cells) and Dijkstra's shortest paths on it;
- :func:`grid_routes` (TSympOCNet's ``routes`` guess): for each drone a shortest path
  on a grid of the free space (cells whose clearance to every obstacle and wall is >=
  `margin`), with a cost that prefers the middle of corridors and, for later drones,
  cells away from the routes already taken; :func:`best_routes` tries the routing
  orders and keeps the cheapest timed routes; :func:`smooth_route` smooths a route
  without moving a point into an obstacle;
- :func:`polyline_at` and :func:`route_states`: the routes timed by the rest-to-rest
  cubic of arc length (:func:`planners.guesses.timing.rest_to_rest`). The IPOPT
  baseline's grid guess (:func:`planners.baselines.collocation.grid_path_guess`) uses
  the same router and timing.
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
from scipy.spatial import cKDTree

from planners.guesses.timing import rest_to_rest
from planners.problem import ControlProblem
from tsymp_env.geometry import static_clearances

__all__ = ["best_routes", "free_clearance", "grid_edges", "grid_points", "grid_routes",
           "nearest_free", "polyline_at", "route_cost", "route_states", "shortest_grid_paths",
           "smooth_route"]

_static_clearances = jax.jit(static_clearances)


def free_clearance(points: np.ndarray, problem: ControlProblem) -> np.ndarray:
    """Smallest obstacle/wall clearance of each point (shape (N, dim) -> (N,))."""
    return np.asarray(_static_clearances(jnp.asarray(points), problem.geometry, problem.radius))


def grid_points(axes: list[np.ndarray]) -> np.ndarray:
    """The points of the grid with coordinates `axes` (one 1-D array per dimension).

    Returns:
        Shape (prod of the axes' lengths, dim), the last axis varying fastest.
    """
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(axes))


def grid_edges(shape: tuple[int, ...], free: np.ndarray, spacing: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Directed edges between neighbouring free cells: 8-connected in 2-D, 26 in 3-D.

    Args:
        shape: Cells per axis of the grid (as :func:`grid_points` orders them).
        free: Whether each cell is free, shape (prod(shape),).
        spacing: Cell size; an edge's length is `spacing` times its offset's norm.

    Returns:
        Sources, destinations and lengths of the edges, each shape (E,), both directions
        of every edge listed (offset by offset in ``np.ndindex`` order).
    """
    index = np.arange(int(np.prod(shape))).reshape(shape)
    rows, cols, lengths = [], [], []
    for off in np.ndindex(*(3,) * len(shape)):
        off = np.array(off) - 1
        if not off.any():
            continue
        src = index[tuple(slice(max(0, -o), n - max(0, o)) for o, n in zip(off, shape))].ravel()
        dst = index[tuple(slice(max(0, o), n - max(0, -o)) for o, n in zip(off, shape))].ravel()
        ok = free[src] & free[dst]
        rows.append(src[ok]), cols.append(dst[ok])
        lengths.append(np.full(ok.sum(), spacing * np.linalg.norm(off)))
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(lengths)


def nearest_free(points: np.ndarray, free: np.ndarray, p: np.ndarray) -> tuple[int, float]:
    """The free grid point nearest to `p` (the first on a tie) and its distance."""
    d2 = np.where(free, np.sum((points - p) ** 2, axis=1), np.inf)
    i = int(np.argmin(d2))
    return i, float(np.sqrt(d2[i]))


def shortest_grid_paths(n_points: int, edges: tuple[np.ndarray, np.ndarray, np.ndarray],
                        sources: list[int], targets: list[int]) -> list[np.ndarray | None]:
    """Dijkstra's shortest path from each source to its target.

    Args:
        n_points: Number of grid points.
        edges: Sources, destinations and weights of the directed edges, each shape (E,).
        sources: One grid index per path.
        targets: One grid index per path.

    Returns:
        Per path the grid indices from source to target, or None if it is unreachable.
    """
    rows, cols, weights = edges
    graph = coo_matrix((weights, (rows, cols)), shape=(n_points, n_points)).tocsr()
    dist, pred = dijkstra(graph, indices=list(sources), return_predecessors=True)
    dist, pred = np.atleast_2d(dist), np.atleast_2d(pred)
    paths: list[np.ndarray | None] = []
    for k, (s, g) in enumerate(zip(sources, targets)):
        if not np.isfinite(dist[k, g]):
            paths.append(None)
            continue
        path = [int(g)]
        while path[-1] != s:
            path.append(int(pred[k, path[-1]]))
        paths.append(np.array(path[::-1]))
    return paths


def grid_routes(problem: ControlProblem, *, margin: float = 0.01, cell: float = 0.01,
                centre_weight: float = 2.0, avoid_weight: float = 20.0,
                avoid_radius: float = 0.05, order: list[int] | None = None,
                avoid: list[np.ndarray] = ()) -> list[np.ndarray]:
    """A shortest grid path from every drone's start (or some drones') to its goal.

    Args:
        problem: A 2-D or 3-D control problem with a room (its radius, geometry, x0, xT).
        margin: Clearance kept on top of the drone radius (cells closer are blocked).
        cell: Grid spacing.
        centre_weight: Extra cost per unit length, scaled by exp(-clearance / 0.02),
            that keeps routes off the walls.
        avoid_weight: Extra cost per unit length of cells within `avoid_radius` of an
            earlier drone's route.
        avoid_radius: See `avoid_weight`.
        order: The drones routed, in the order they are routed (default all, 0, 1, ...):
            distinct drone indices, all of them or some (a re-plan's detour routes only
            the drones whose path is blocked).
        avoid: Polylines (k, dim) whose cells within `avoid_radius` cost as an earlier
            route's do (the paths of drones that are not routed).

    Returns:
        One polyline per routed drone, shape (k_i, dim), from its start to its goal, in
        the order of the drones' indices.

    Raises:
        ValueError: If the problem has no room, `cell` or `margin` is out of range,
            `order` repeats a drone or names one out of range, or a drone's start or goal
            cannot be joined on the grid (try a smaller `margin` or `cell`).
    """
    if problem.geometry.room is None:
        raise ValueError(f"initial guess 'routes' needs a problem with a room (walls), "
                         f"got room {problem.geometry.room!r}")
    if not (cell > 0 and margin >= 0):
        raise ValueError(f"`cell` must be > 0 and `margin` >= 0, got {cell!r}, {margin!r}")
    order = list(range(problem.n_agents)) if order is None else [int(i) for i in order]
    if len(set(order)) != len(order) or not all(0 <= i < problem.n_agents for i in order):
        raise ValueError(f"`order` must list distinct drones of 0..{problem.n_agents - 1}, "
                         f"got {order!r}")
    room = np.asarray(problem.geometry.room, np.float64)
    lo, hi = room[:, 0] + problem.radius, room[:, 1] - problem.radius
    shape = tuple(int(n) for n in np.floor((hi - lo) / cell).astype(int) + 1)
    pts = grid_points([lo[a] + cell * np.arange(n) for a, n in enumerate(shape)])
    clear = free_clearance(pts, problem)
    free = clear >= margin
    rows, cols, lengths = grid_edges(shape, free, cell)
    cell_cost = 1.0 + centre_weight * np.exp(-np.maximum(clear, 0.0) / 0.02)
    routes: dict[int, np.ndarray] = {}
    near = np.zeros(len(pts))

    def mark(route: np.ndarray) -> np.ndarray:  # the cells within avoid_radius of route[::2]
        d, _ = cKDTree(route[::2]).query(pts, distance_upper_bound=avoid_radius)
        return np.maximum(near, (d < avoid_radius).astype(np.float64))

    for path in avoid:
        near = mark(np.asarray(path, np.float64).reshape(-1, pts.shape[1]))
    starts = np.asarray(problem.positions(problem.x0))
    goals = np.asarray(problem.positions(problem.xT))
    for i in order:
        weight = cell_cost + avoid_weight * near
        w = lengths * 0.5 * (weight[rows] + weight[cols])
        start, goal = starts[i], goals[i]
        # The ends may sit closer to a wall than `margin` (the maze's corners are 5 mm
        # from the room walls): join them to the nearest free cell within reach.
        (s, ds), (g, dg) = nearest_free(pts, free, start), nearest_free(pts, free, goal)
        reach = margin + 2.0 * cell
        (path,) = shortest_grid_paths(len(pts), (rows, cols, w), [s], [g])
        if ds > reach or dg > reach or path is None:
            raise ValueError(f"drone {i}: no grid path from {start.tolist()} to {goal.tolist()} "
                             f"with margin {margin!r} and cell {cell!r}; lower them")
        route = np.concatenate([start[None], pts[path], goal[None]])
        routes[i] = route
        near = mark(route)
    return [routes[i] for i in sorted(routes)]


def _resample_by_arc_length(route: np.ndarray, n: int) -> np.ndarray:
    """`n` points of the polyline `route` (k, dim), evenly spaced in arc length."""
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
        route: Polyline, shape (k, dim).
        problem: The problem whose obstacles and walls (with its radius) the route avoids.
        margin: Clearance on top of the drone radius a point may not go below.
        n_points: Points of the (arc-length resampled) output.
        iterations: Laplacian smoothing sweeps (a point's move is undone if it would
            break `margin`).
    """
    r = _resample_by_arc_length(np.asarray(route, np.float64), n_points)
    for _ in range(iterations):
        new = r.copy()
        new[1:-1] = 0.5 * r[1:-1] + 0.25 * (r[:-2] + r[2:])
        ok = free_clearance(new, problem) >= margin
        ok[[0, -1]] = True
        r = np.where(ok[:, None], new, r)
        r = _resample_by_arc_length(r, n_points)
    return r


def polyline_at(route: np.ndarray, fractions: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Points at the given fractions of a polyline's arc length, and its tangents there.

    Args:
        route: Polyline, shape (k, dim), k >= 2.
        fractions: Fractions of the arc length in [0, 1], shape (K,).

    Returns:
        Positions and unit tangents (zero-length segments give a zero tangent), each shape
        (K, dim), and the polyline's arc length.
    """
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    target = fractions * s[-1]
    k = np.clip(np.searchsorted(s, target, side="right") - 1, 0, len(seg) - 1)
    a = np.clip((target - s[k]) / np.maximum(seg[k], 1e-12), 0.0, 1.0)
    positions = route[k] + a[:, None] * (route[k + 1] - route[k])
    tangents = (route[k + 1] - route[k]) / np.maximum(seg[k], 1e-12)[:, None]
    return positions, tangents, float(s[-1])


def route_states(routes: list[np.ndarray], times: np.ndarray, horizon: float) -> np.ndarray:
    """States x = (positions, velocities), shape (N, 2 M d), moving along `routes`.

    Every drone covers its route's arc length S as S s(t / T), the rest-to-rest cubic
    s(tau) = 3 tau^2 - 2 tau^3 (:func:`planners.guesses.timing.rest_to_rest`): at rest
    at both ends.
    """
    tau = np.asarray(times, np.float64) / horizon
    frac, dfrac = rest_to_rest(tau)
    dfrac = dfrac / horizon
    pos, vel = [], []
    for route in routes:
        w, tangent, length = polyline_at(route, frac)
        pos.append(w)
        vel.append(tangent * (dfrac * length)[:, None])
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
