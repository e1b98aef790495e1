"""Neighbour lists for the pair penalty: only pairs within a cut-off matter (issue 16).

The penalty of :mod:`planners.problem` takes every one of the M(M-1)/2 drone pairs at
every time sample, and the loss differentiates it twice (the Hamiltonian vector field is a
gradient, and the loss is differentiated again). Pairs far apart contribute nothing: the
"sum" barrier is exactly zero from its cut-off a on, and the "max" penalty only sees the
closest constraint. With ``TSympOCNetConfig(neighbours=k)`` the loss takes, at every time
sample, each drone's k nearest drones and evaluates the pair penalty on those pairs only:

- the list is found from the positions of the current step without gradient, at every
  loss evaluation inside the jitted step (:func:`nearest_neighbours`): one top-k over the
  distance matrix up to 1 + max(4 k, 64) drones, above that a top-k over the max(4 k, 64)
  drones next to each one in the order along the axis of widest spread (a sort, so
  O(M log M));
- the list has the static shape (M, k), k capped at M - 1, so a new list never
  recompiles; a pair in both drones' lists is kept once (in the list of its lower index);
- the penalty and its two derivatives then cost O(M k) per time sample instead of O(M^2).

Exactness. A pair (i, j) is left out only if j is not in i's list nor i in j's: then j is
at least as far from i as i's k-th neighbour, or outside i's search window and at least
the window's gap along the sorted axis away. Every pair closer than :func:`listed_below`
is therefore in the list, and

- "sum": the penalty, the vector field and the loss gradient equal the all-pairs ones (up
  to the rounding of a sum taken in another order) wherever ``listed_below >= cutoff``;
- "max": they are equal wherever the closest pair is listed, which the exact search
  (up to 1 + max(4 k, 64) drones) guarantees for every k >= 1: the closest pair is the
  nearest neighbour of both its drones, and the max sees only it (exact ties aside).

A left-out pair enters the penalty at the clearance :func:`far_clearance`, where neither
penalty sees it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from planners.problem import ControlProblem, cutoff_barrier_penalty, log_barrier_penalty
from tsymp_env.checks import check_int
from tsymp_env.geometry import obstacle_clearances, safe_norm, wall_clearances

__all__ = ["far_clearance", "listed_below", "nearest_neighbours", "neighbour_constraints",
           "neighbour_penalty", "neighbour_residuals", "neighbour_vector_field",
           "pair_mask", "time_neighbours"]


def _window(positions: jax.Array, k: int) -> tuple[jax.Array, jax.Array] | None:
    """Candidates of each drone and a distance that every other drone is beyond.

    With more than ``1 + max(4 k, 64)`` drones, the candidates of a drone are the
    ``max(4 k, 64)`` drones next to it in the order along the axis of widest spread (its
    window, itself masked out later); every drone outside the window is at least the
    gap along that axis to the window's ends away. None below that size (every drone is
    a candidate).

    Returns:
        (candidates, gap): indices, shape (n_agents, c + 1) (the drone itself included),
        and distances, shape (n_agents,) (+inf where the window reaches both ends).
    """
    m = positions.shape[0]
    c = max(4 * k, 64)
    if c >= m - 1:
        return None
    axis = jnp.argmax(jnp.var(positions, axis=0))
    s = jnp.take(positions, axis, axis=1)
    order = jnp.argsort(s)
    rank = jnp.zeros((m,), jnp.int32).at[order].set(jnp.arange(m, dtype=jnp.int32))
    start = jnp.clip(rank - c // 2, 0, m - 1 - c)
    ranks = start[:, None] + jnp.arange(c + 1)[None, :]
    sorted_s = s[order]
    left = jnp.where(start > 0, s - sorted_s[jnp.maximum(start - 1, 0)], jnp.inf)
    right_rank = start + c + 1
    right = jnp.where(right_rank < m, sorted_s[jnp.minimum(right_rank, m - 1)] - s, jnp.inf)
    return order[ranks], jnp.minimum(left, right)


def _search(positions: jax.Array, k: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(neighbours (M, k), their squared distances (M, k), gap (M,)) of capped `k` >= 1."""
    m = positions.shape[0]
    window = _window(positions, k)
    if window is None:
        d2 = jnp.sum((positions[:, None, :] - positions[None, :, :]) ** 2, axis=-1)
        d2 = jnp.where(jnp.eye(m, dtype=bool), jnp.inf, d2)
        values, idx = jax.lax.top_k(-d2, k)
        return idx.astype(jnp.int32), -values, jnp.full((m,), jnp.inf, positions.dtype)
    cand, gap = window
    d2 = jnp.sum((positions[cand] - positions[:, None, :]) ** 2, axis=-1)
    d2 = jnp.where(cand == jnp.arange(m)[:, None], jnp.inf, d2)
    values, idx = jax.lax.top_k(-d2, k)
    return jnp.take_along_axis(cand, idx, axis=1).astype(jnp.int32), -values, gap


def nearest_neighbours(positions: jax.Array, k: int) -> jax.Array:
    """Each drone's k nearest other drones, nearest first (found without gradient).

    Up to ``1 + max(4 k, 64)`` drones the search is exact (one top-k over the distance
    matrix); above, each drone's k nearest among the ``max(4 k, 64)`` drones next to it
    along the axis of widest spread (O(M log M)): the true k nearest wherever they lie
    within that window, which :func:`listed_below` accounts for.

    Args:
        positions: Drone centres, shape (n_agents, dim).
        k: Neighbours per drone (>= 1); capped at n_agents - 1.

    Returns:
        Indices, shape (n_agents, min(k, n_agents - 1)), int32.

    Raises:
        ValueError: If `k` < 1.
        TypeError: If `k` is not an int.
    """
    w = jax.lax.stop_gradient(positions)
    m = w.shape[0]
    k = min(check_int("neighbours", k, minimum=1), m - 1)
    if k <= 0:
        return jnp.zeros((m, 0), jnp.int32)
    return _search(w, k)[0]


def time_neighbours(problem: ControlProblem, x: jax.Array, k: int) -> jax.Array:
    """:func:`nearest_neighbours` at every time sample of the states `x`, shape (N, n).

    Returns:
        Indices, shape (N, n_agents, min(k, n_agents - 1)).
    """
    return jax.vmap(lambda w: nearest_neighbours(w, k))(problem.positions(x))


def pair_mask(neighbours: jax.Array) -> jax.Array:
    """Which entries of a neighbour list to keep: each pair once, shape (n_agents, k).

    Entry (i, a) names the pair {i, j} with j = neighbours[i, a]. It is dropped when the
    same pair is also listed by j (i among j's neighbours) and j < i.
    """
    m = neighbours.shape[0]
    i = jnp.arange(m, dtype=neighbours.dtype)[:, None]
    listed_by_j = jnp.any(neighbours[neighbours] == i[:, :, None], axis=-1)
    return (i < neighbours) | ~listed_by_j


def far_clearance(problem: ControlProblem) -> float:
    """A clearance at which neither penalty sees a pair (a left-out pair's stand-in).

    The "sum" barrier is zero from its cut-off on; the "max" one is floored at zero,
    and beta_l(2) = -log 2 < 0 for every l < 2.
    """
    return max(2.0, problem.cutoff)


def neighbour_constraints(problem: ControlProblem, x: jax.Array, neighbours: jax.Array,
                          fill: float | None = None) -> jax.Array:
    """h(x) with the pairs restricted to a neighbour list, flat.

    Walls and obstacles as in :meth:`planners.problem.ControlProblem.constraints`, then
    the listed pairs (n_agents * k entries, the drones' own order), a left-out entry set
    to `fill` (default :func:`far_clearance`).

    Args:
        problem: The control problem.
        x: One state, shape (n,).
        neighbours: Its neighbour list, shape (n_agents, k).
        fill: Value of the left-out entries.
    """
    w = problem.positions(x)
    m, k = neighbours.shape
    j = neighbours.ravel()
    i = jnp.repeat(jnp.arange(m), k)
    pairs = safe_norm(w[i] - w[j]) - 2.0 * problem.radius  # as geometry.pair_clearances
    far = far_clearance(problem) if fill is None else fill
    pairs = jnp.where(pair_mask(neighbours).ravel(), pairs, jnp.asarray(far, pairs.dtype))
    parts = [wall_clearances(w, problem.geometry.room, problem.radius).ravel(),
             obstacle_clearances(w, problem.geometry, problem.radius).ravel(), pairs]
    return jnp.concatenate(parts)


def neighbour_penalty(problem: ControlProblem, x: jax.Array, neighbours: jax.Array,
                      eps: jax.Array | float, l: jax.Array | float) -> jax.Array:
    """eps * U_l(h(x)) with the pairs of `neighbours` (as ``problem.penalty``)."""
    h = neighbour_constraints(problem, x, neighbours)
    if problem.penalty_kind == "sum":
        return eps * cutoff_barrier_penalty(h, l, problem.cutoff)
    return eps * log_barrier_penalty(h, l)


def _hamiltonian(problem: ControlProblem, x: jax.Array, p: jax.Array, neighbours: jax.Array,
                 eps: jax.Array | float, l: jax.Array | float) -> jax.Array:
    return problem.kinetic_hamiltonian(x, p) - neighbour_penalty(problem, x, neighbours, eps, l)


def neighbour_vector_field(problem: ControlProblem, x: jax.Array, p: jax.Array,
                           neighbours: jax.Array, eps: jax.Array | float,
                           l: jax.Array | float) -> tuple[jax.Array, jax.Array]:
    """(x', p') = (dH/dp, -dH/dx) of one phase-space point, pairs from `neighbours`."""
    dx, dp = jax.grad(_hamiltonian, argnums=(1, 2))(problem, x, p, neighbours, eps, l)
    return dp, -dx


def neighbour_residuals(problem: ControlProblem, x: jax.Array, p: jax.Array, xdot: jax.Array,
                        pdot: jax.Array, neighbours: jax.Array, eps: jax.Array | float,
                        l: jax.Array | float) -> tuple[jax.Array, jax.Array]:
    """x' - dH/dp and p' + dH/dx at N times, each shape (N, n); lists shape (N, M, k)."""
    def field(xi: jax.Array, pi: jax.Array, ni: jax.Array) -> tuple[jax.Array, jax.Array]:
        return neighbour_vector_field(problem, xi, pi, ni, eps, l)

    fx, fp = jax.vmap(field)(x, p, neighbours)
    return xdot - fx, pdot - fp


def listed_below(positions: jax.Array, neighbours: jax.Array, radius: float) -> jax.Array:
    """A clearance below which every pair is in the list of :func:`nearest_neighbours`.

    A pair (i, j) is left out only if j is not in i's list: then j is at least as far from
    i as i's k-th neighbour, or outside i's search window, at least the window's gap away.

    Args:
        positions: Drone centres, shape (n_agents, dim).
        neighbours: Their list (:func:`nearest_neighbours`), shape (n_agents, k).
        radius: Drone radius C_d.

    Returns:
        The least over drones of min(clearance to the k-th listed neighbour, gap - 2 C_d)
        (+inf when the list holds every other drone): the "sum" penalty is exact where it
        is >= the cut-off.
    """
    w = jax.lax.stop_gradient(positions)
    m, k = neighbours.shape
    if k >= m - 1:
        return jnp.asarray(jnp.inf, w.dtype)
    window = _window(w, k)
    gap = jnp.inf if window is None else window[1]
    kth = safe_norm(w - w[neighbours[:, -1]])
    return jnp.min(jnp.minimum(kth, gap)) - 2.0 * radius
