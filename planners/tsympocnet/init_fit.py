"""A route initial guess for TSympOCNet: grid shortest paths, then the network fitted to them.

TSympOCNet starts from its latent solution, the straight rest-to-rest cubic of every
drone. In the maze that line crosses six or seven walls per drone, and a wall's
clearance is an unsigned distance minus its thickness: a path more than halfway
through a wall is pushed on through it by the barrier, never back, so training from
the straight line ends with paths that tunnel through walls (measured in
``docs/planner.md``). This module gives the network a start in a collision-free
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

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from planners.guesses.grid import best_routes, route_states
from planners.guesses.optimised import CLEAR_START_LEVELS, PENALTY_LEVELS, optimised_offsets
from planners.guesses.paths import bump_paths, roundabout_offsets
from planners.guesses.slots import slot_offsets
from planners.problem import ControlProblem
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.latent import solve_latent
from planners.tsympocnet.loss import Model

__all__ = ["GUESS_SHAPES", "fit_route_params", "initial_params", "optimised_init_params",
           "path_costates", "roundabout_init_params", "route_init_params",
           "slots_init_params"]

GUESS_SHAPES = 8  # bump shapes per drone and axis of the "optimised" guess
GUESS_MARGIN = 0.005  # the clearance the "optimised" guess keeps at its sample times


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
        w: Positions, shape (N, M, dim).
        v: Velocities, shape (N, M, dim).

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
    """Fits `model` to :func:`planners.guesses.bump_paths` with `offsets` ((J,) M, dim).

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


def optimised_init_params(problem: ControlProblem, config: TSympOCNetConfig, model: Model, *,
                          key: jax.Array, steps: int = 4000) -> Any:
    """Parameters of `model` whose trajectory follows the optimised bump guess.

    :func:`planners.guesses.optimised.optimised_offsets`: the bump family's least-cost
    paths (:data:`GUESS_SHAPES` shapes) that keep :data:`GUESS_MARGIN` from every drone,
    wall and obstacle at its sample times, started from the roundabout, or from the slot
    guess where the scenario has obstacles and the slot guess places every drone (the
    roundabout's uniform offsets drive drones through boxes), then at the penalty weights
    :data:`~planners.guesses.optimised.CLEAR_START_LEVELS` (a clear start kept clear).
    The network is fitted to their states and Pontryagin costates (:func:`path_costates`).
    """
    w0, wT, v0, vT = _boundary(problem)
    start, levels = roundabout_offsets(w0, wT), PENALTY_LEVELS
    g = problem.geometry
    if g.circle_radii.shape[0] or g.segment_half_widths.shape[0] or g.box_lows.shape[0]:
        slots, misses = slot_offsets(w0, wT, v0, vT, problem.horizon, g, problem.radius)
        if not misses:  # every slot path keeps clear: start there, at a high weight
            start, levels = slots, CLEAR_START_LEVELS
    guess = optimised_offsets(w0, wT, v0, vT, problem.horizon, g, problem.radius,
                              drag=problem.drag, velocity_cost=problem.velocity_cost,
                              start=start, shapes=GUESS_SHAPES, margin=GUESS_MARGIN,
                              reach=0.1, levels=levels)
    return _fit_bump_paths(problem, config, model, guess.offsets, key=key, steps=steps,
                           fit_costate=True)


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
    if config.initial_guess == "optimised":
        return optimised_init_params(problem, config, model, key=key,
                                     steps=config.guess_fit_steps)
    return None
