"""Optimised bump offsets: the cheapest paths of the bump family that keep clear.

Every drone flies its cubic Hermite path plus ``sum_j offsets[j] b_j(tau)``
(:func:`planners.guesses.paths.bump_paths`, J shapes). The offsets are M J dim numbers, and
the paths, velocities and accelerations are linear in them, so the control cost

    J(offsets) = 1/2 int |u|^2 + c/2 int |v|^2,    u = a + k v|v| (componentwise drag),

is cheap to evaluate and to differentiate. :func:`optimised_offsets` minimises it with a
quadratic penalty on every clearance (pairs, walls, obstacles) below `margin` at `samples`
uniform times, raising the penalty weight level by level (L-BFGS-B from SciPy on JAX
gradients, float64), from a start such as the roundabout. From a start that already keeps
clear, begin at a high weight (``levels``): from weight 10 the 3-D swarm's slot paths
ended 0.33 deep in its boxes, from 1e3 they kept clear. The pair terms are the (time,
pair)s closer than ``reach`` at the start of a level; a level is run again with more of
them if one it left out ended below the margin. It is a guess, not a plan: the
clearances hold at the sample times, and the network that is fitted to it is trained on
the Pontryagin system afterwards.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from planners.guesses.paths import bump_basis, hermite_paths
from tsymp_env.checks import check_float, check_int
from tsymp_env.geometry import (
    Geometry,
    obstacle_clearances,
    pair_clearances,
    safe_norm,
    wall_clearances,
)

__all__ = ["CLEAR_START_LEVELS", "PENALTY_LEVELS", "OptimisedGuess", "optimised_offsets"]

PENALTY_LEVELS = (1e1, 1e2, 1e3, 1e4, 1e5)  # the penalty weights, level by level
CLEAR_START_LEVELS = (1e3, 1e4, 1e5)  # from a start that keeps clear (the slot guess)


class OptimisedGuess(NamedTuple):
    """Outcome of :func:`optimised_offsets`.

    Attributes:
        offsets: Shape (J, M, dim).
        cost: The control cost of the paths at the sample times (trapezoid rule).
        min_clearance: The least clearance (pairs, walls, obstacles) at the sample times.
        iterations: L-BFGS-B iterations over all levels.
    """

    offsets: np.ndarray
    cost: float
    min_clearance: float
    iterations: int


def optimised_offsets(w0: np.ndarray, wT: np.ndarray, v0: np.ndarray, vT: np.ndarray,
                      horizon: float, geometry: Geometry, radius: float, *, drag: float = 0.0,
                      velocity_cost: float = 0.0, start: np.ndarray | None = None,
                      shapes: int = 4, margin: float = 0.005, samples: int = 201,
                      reach: float = 0.3, max_iter: int = 200,
                      levels: Sequence[float] = PENALTY_LEVELS) -> OptimisedGuess:
    """The offsets of the bump family with the least control cost that keep `margin`.

    Args:
        w0: Start positions, shape (M, dim).
        wT: Goal positions, shape (M, dim).
        v0: Start velocities, shape (M, dim).
        vT: Goal velocities, shape (M, dim).
        horizon: T.
        geometry: Walls and obstacles (:meth:`tsymp_env.scenario.Scenario.geometry`).
        radius: Drone radius.
        drag: Drag coefficient k.
        velocity_cost: Weight c of the velocity cost.
        start: Starting offsets, shape (M, dim) (the sin^2 shape) or (J, M, dim); None
            starts from the Hermite paths.
        shapes: J, the bump shapes per drone and axis (>= 1).
        margin: Clearance the penalty keeps (> 0).
        samples: Uniform sample times, both ends included (>= 3).
        reach: (time, pair)s farther apart than this at a level's start are left out of it.
        max_iter: L-BFGS-B iterations per level.
        levels: The penalty weights, one L-BFGS-B run each (positive, increasing).

    Raises:
        ValueError: On a bad argument (named in the message).
    """
    shapes = check_int("shapes", shapes, minimum=1)
    samples = check_int("samples", samples, minimum=3)
    max_iter = check_int("max_iter", max_iter, minimum=1)
    margin = check_float("margin", margin, minimum=0, exclusive=True)
    reach = check_float("reach", reach, minimum=0, exclusive=True)
    levels = tuple(float(mu) for mu in levels)
    if not levels or min(levels) <= 0 or any(b <= a for a, b in zip(levels, levels[1:])):
        raise ValueError(f"`levels` must be positive and increasing, got {levels!r}")
    w0 = np.asarray(w0, np.float64)
    m, dim = w0.shape
    x = np.zeros((shapes, m, dim))
    if start is not None:
        start = np.asarray(start, np.float64)
        start = start[None] if start.ndim == 2 else start
        if start.shape[1:] != (m, dim) or start.shape[0] > shapes:
            raise ValueError(f"`start` must have shape ({m}, {dim}) or (J <= {shapes}, {m}, "
                             f"{dim}), got {start.shape}")
        x[:start.shape[0]] = start
    tau = np.linspace(0.0, 1.0, samples)
    w_h, v_h, a_h = hermite_paths(w0, wT, v0, vT, horizon, tau, derivatives=2)
    basis = [bump_basis(tau, shapes, horizon, order) for order in range(3)]
    weights = np.full(samples, horizon / (samples - 1))
    weights[[0, -1]] /= 2
    iterations = 0
    with jax.enable_x64(True):
        base = [jnp.asarray(a) for a in (w_h, v_h, a_h)]
        B = [jnp.asarray(b) for b in basis]
        wts = jnp.asarray(weights)

        def paths(off: jax.Array) -> list[jax.Array]:
            return [h + jnp.einsum("jk,jmd->kmd", b, off) for h, b in zip(base, B)]

        def cost(off: jax.Array) -> jax.Array:
            _, v, a = paths(off)
            u = a + drag * v * jnp.abs(v)
            return 0.5 * jnp.sum(wts[:, None, None] * (u**2 + velocity_cost * v**2))

        all_i, all_j = np.triu_indices(m, 1)

        def fixed_clearances(w: jax.Array) -> jax.Array:
            """Walls and obstacles at every sample time, shape (K, n_fixed)."""
            return jax.vmap(lambda wk: jnp.concatenate([
                wall_clearances(wk, geometry.room, radius).ravel(),
                obstacle_clearances(wk, geometry, radius).ravel()]))(w)

        def objective(flat: jax.Array, mu: jax.Array, k: jax.Array, i: jax.Array,
                      j: jax.Array) -> jax.Array:
            off = flat.reshape(shapes, m, dim)
            w = paths(off)[0]
            pairs = safe_norm(w[k, i] - w[k, j]) - 2.0 * radius  # the listed (time, pair)s
            short = jnp.sum(jnp.maximum(margin - fixed_clearances(w), 0.0)**2)
            short = short + jnp.sum(jnp.maximum(margin - pairs, 0.0)**2)
            return cost(off) + mu * short / samples

        value_and_grad = jax.jit(jax.value_and_grad(objective))

        @jax.jit
        def time_pair_clearances(off: jax.Array) -> jax.Array:
            """Every pair at every sample time, shape (K, n_pairs), triu order."""
            return jax.vmap(lambda wk: pair_clearances(wk, radius))(paths(off)[0])

        def close(off: np.ndarray, within: float) -> set[tuple[int, int]]:
            k, pair = np.nonzero(np.asarray(time_pair_clearances(jnp.asarray(off))) < within)
            return set(zip(k.tolist(), pair.tolist()))

        def fun(flat: np.ndarray, mu: float, *listed: jax.Array) -> tuple[float, np.ndarray]:
            v, g = value_and_grad(jnp.asarray(flat), mu, *listed)
            return float(v), np.asarray(g, np.float64)

        for mu in levels:
            listed = close(x, reach)
            while True:
                k, pair = (np.asarray(sorted(listed), dtype=np.int64).reshape(-1, 2).T)
                args = (mu, jnp.asarray(k), jnp.asarray(all_i[pair]), jnp.asarray(all_j[pair]))
                result = scipy.optimize.minimize(fun, x.ravel(), args=args, jac=True,
                                                 method="L-BFGS-B",
                                                 options={"maxiter": max_iter})
                iterations += int(result.nit)
                after = result.x.reshape(x.shape)
                if close(after, margin) <= listed:
                    break
                listed |= close(after, reach)
            x = after
        off = jnp.asarray(x)
        w = paths(off)[0]
        least = float(jnp.min(jnp.concatenate([fixed_clearances(w).ravel(),
                                               time_pair_clearances(off).ravel()])))
        return OptimisedGuess(offsets=x, cost=float(cost(off)), min_clearance=least,
                              iterations=iterations)
