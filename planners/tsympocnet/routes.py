"""A route initial guess for TSympOCNet: grid shortest paths, then the network fitted to them.

TSympOCNet starts from its latent solution, the straight rest-to-rest cubic of every
drone. In the maze that line crosses six or seven walls per drone, and a wall's
clearance is an unsigned distance minus its thickness: a path more than halfway
through a wall is pushed on through it by the barrier, never back, so training from
the straight line ends with paths that tunnel through walls (measured in
``docs/readme_maze.md``). This module gives the network a start in a collision-free
homotopy class instead:

1. :func:`grid_routes`: for each drone a shortest path on a grid of the free space
   (cells whose clearance to every obstacle and wall, with the problem's drone radius,
   is >= `margin`; the clearances are :mod:`tsymp_env.geometry`'s), with a cost
   that prefers the middle of corridors and, for later drones, cells away from the
   routes already taken (so the two drones of a diagonal do not meet head-on in one
   corridor); :func:`best_routes` tries the routing orders and keeps the one whose
   timed routes have the least control cost (:func:`route_cost`);
2. :func:`smooth_route`: Laplacian smoothing of each polyline that never moves a point
   into an obstacle;
3. :func:`route_states`: the routes timed by the rest-to-rest cubic of arc length,
   s(tau) = 3 tau^2 - 2 tau^3, as states x = (positions, velocities) at given times;
4. :func:`fit_route_params`: Adam on the squared distance between the network's x(t)
   and those states (the costate is left to the physics training).

:func:`route_init_params` chains them. The trainer calls it when the config's
``initial_guess`` is ``"routes"`` (the ``fast-maze`` preset) and trains from its
parameters instead of the network's identity-like initialisation.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from planners.guesses import bump_paths, roundabout_offsets, slot_offsets
from planners.problem import ControlProblem
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.latent import solve_latent
from planners.tsympocnet.loss import Model
from tsymp_env.geometry import static_clearances

__all__ = ["best_routes", "fit_route_params", "grid_routes", "initial_params",
           "path_costates", "roundabout_init_params", "route_cost", "route_init_params",
           "route_states", "slots_init_params", "smooth_route"]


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


def fit_route_params(model: Model, problem: ControlProblem, config: TSympOCNetConfig,
                     states: np.ndarray, times: np.ndarray, *, key: jax.Array,
                     steps: int = 3000, learning_rate: float = 1e-2,
                     costates: np.ndarray | None = None) -> Any:
    """Network parameters whose x(t) (and p(t)) fit `states` (`costates`) at `times`.

    Least squares, Adam. Without `costates` the costate is left to the physics training.

    Args:
        model: The TSympOCNet model of `problem`.
        problem: The (second-order) control problem.
        config: The run's config (latent grid, dtype).
        states: Target states, shape (N, n).
        times: Their times, shape (N,).
        key: PRNG key of the initialisation.
        steps: Adam steps.
        learning_rate: Adam learning rate.
        costates: Target costates, shape (N, n), or None.
    """
    dtype = jnp.dtype(config.dtype)
    latent = solve_latent(problem, config.latent_grid, dtype)
    t = jnp.asarray(times, dtype)
    target = jnp.asarray(states, dtype)
    target_p = None if costates is None else jnp.asarray(costates, dtype)
    half = problem.state_dim // 2
    # Velocities are about 5x larger than position errors that matter; weigh them down.
    scale = jnp.concatenate([jnp.ones(half, dtype), jnp.full(half, 0.1, dtype)])
    opt = optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=0.01))

    def loss(params: Any) -> jax.Array:
        x, p = model.trajectory(params, latent, t)[:2]
        value = jnp.mean(((x - target) * scale) ** 2)
        if target_p is not None:
            value = value + jnp.mean((0.1 * (p - target_p)) ** 2)
        return value

    @jax.jit
    def run(params: Any) -> tuple[Any, jax.Array]:
        def body(carry: Any, _: Any) -> tuple[Any, jax.Array]:
            p, s = carry
            value, grads = jax.value_and_grad(loss)(p)
            updates, s = opt.update(grads, s, p)
            return (optax.apply_updates(p, updates), s), value

        (params, _), values = jax.lax.scan(body, (params, opt.init(params)), None, length=steps)
        return params, values

    params, _ = run(model.init(key))
    return params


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


def route_init_params(problem: ControlProblem, config: TSympOCNetConfig, model: Model, *,
                      key: jax.Array, margin: float = 0.01, steps: int = 4000) -> Any:
    """Parameters of `model` whose trajectory follows collision-free grid routes.

    Args:
        problem: The (second-order) control problem (2-D, with a room).
        config: The run's config.
        model: The model to fit (TSympOCNet or the PINN).
        key: PRNG key of the initialisation.
        margin: Clearance the grid routes keep on top of the problem's radius.
        steps: Adam steps of the fit.
    """
    routes = best_routes(problem, margin=margin)
    times = np.linspace(0.0, problem.horizon, 400)
    states = route_states(routes, times, problem.horizon)
    return fit_route_params(model, problem, config, states, times, key=key, steps=steps)


def _boundary(problem: ControlProblem) -> tuple[np.ndarray, ...]:
    """w0, wT, v0, vT of `problem`, each shape (M, dim)."""
    m, d, half = problem.n_agents, problem.dim, problem.state_dim // 2
    return tuple(np.asarray(a, np.float64).reshape(m, d) for a in (
        problem.x0[:half], problem.xT[:half], problem.x0[half:], problem.xT[half:]))


def path_costates(problem: ControlProblem, times: np.ndarray, w: np.ndarray,
                  v: np.ndarray) -> np.ndarray:
    """The costate along a path from Pontryagin's conditions without the penalty term.

    u = v' + k v|v| is B^T p = p_v, and p_v' = -dH/dv gives
    p_w = -p_v' + 2 k p_v |v| + c v (componentwise |v|; derivatives by second-order
    finite differences). The penalty enters only p_w', so this is the costate the path
    would have where no constraint is active.

    Args:
        problem: The (second-order) control problem.
        times: Times, shape (N,).
        w, v: Positions and velocities, each shape (N, M, dim).

    Returns:
        Costates, shape (N, n), in the state layout.
    """
    t = np.asarray(times, np.float64)
    u = np.gradient(v, t, axis=0, edge_order=2) + problem.drag * v * np.abs(v)
    p_w = (-np.gradient(u, t, axis=0, edge_order=2) + 2 * problem.drag * u * np.abs(v)
           + problem.velocity_cost * v)
    return np.concatenate([p_w.reshape(len(t), -1), u.reshape(len(t), -1)], axis=-1)


def _fit_bump_paths(problem: ControlProblem, config: TSympOCNetConfig, model: Model,
                    offsets: np.ndarray, *, key: jax.Array, steps: int,
                    fit_costate: bool = False) -> Any:
    """Fits `model` to :func:`planners.guesses.bump_paths` with `offsets` (M, dim).

    With `fit_costate` the costate is fitted too (:func:`path_costates`).
    """
    times = np.linspace(0.0, problem.horizon, 400)
    w, v = bump_paths(*_boundary(problem), problem.horizon, times / problem.horizon, offsets)
    states = np.concatenate([w.reshape(len(times), -1), v.reshape(len(times), -1)], axis=-1)
    costates = path_costates(problem, times, w, v) if fit_costate else None
    return fit_route_params(model, problem, config, states, times, key=key, steps=steps,
                            costates=costates)


def roundabout_init_params(problem: ControlProblem, config: TSympOCNetConfig, model: Model, *,
                           key: jax.Array, amplitude: float = 0.25, steps: int = 4000) -> Any:
    """Parameters of `model` whose trajectory follows the roundabout guess.

    :func:`planners.guesses.roundabout_paths` (the IPOPT baseline's guess): each drone's
    Hermite path offset to its right by `amplitude` times its distance, sin^2-shaped in
    time. For the room swap this puts the network in the rotating homotopy class
    instead of the head-on jam of the straight lines.
    """
    w0, wT, _, _ = _boundary(problem)
    offsets = roundabout_offsets(w0, wT, amplitude)
    return _fit_bump_paths(problem, config, model, offsets, key=key, steps=steps)


def slots_init_params(problem: ControlProblem, config: TSympOCNetConfig, model: Model, *,
                      key: jax.Array, steps: int = 4000) -> Any:
    """Parameters of `model` whose trajectory follows the prioritised slot guess.

    :func:`planners.guesses.slot_offsets`: each drone's Hermite path with a sin^2 bump
    offset, chosen drone by drone so that every path keeps clear of the obstacles and of
    the drones placed before it. It routes the 3-D swarm round its boxes, where the
    roundabout's uniform offset drives drones through them.

    Raises:
        ValueError: If some drone found no offset that keeps the margins (the message
            says how many; raise `reach` or lower `spacing`).
    """
    offsets, misses = slot_offsets(*_boundary(problem), problem.horizon, problem.geometry,
                                   problem.radius)
    if misses:
        raise ValueError(f"the slot guess placed {misses} of {problem.n_agents} drones "
                         f"without the margins; use another `initial_guess`")
    return _fit_bump_paths(problem, config, model, offsets, key=key, steps=steps,
                           fit_costate=True)


def initial_params(problem: ControlProblem, config: TSympOCNetConfig, model: Model, *,
                   key: jax.Array) -> Any:
    """The starting parameters the config's ``initial_guess`` asks for (None: "latent")."""
    if config.initial_guess == "routes":
        return route_init_params(problem, config, model, key=key)
    if config.initial_guess == "roundabout":
        return roundabout_init_params(problem, config, model, key=key)
    if config.initial_guess == "slots":
        return slots_init_params(problem, config, model, key=key)
    return None
