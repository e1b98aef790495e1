"""The slot guess: prioritised planning over lattice offsets of the bump paths."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from planners.guesses.paths import hermite_paths
from tsymp_env.checks import check_int
from tsymp_env.geometry import Geometry, static_clearances

__all__ = ["slot_offsets"]


def _lattice_offsets(dim: int, spacing: float, reach: float) -> np.ndarray:
    """Points of the cubic lattice spacing * Z^dim within `reach` of 0, nearest first."""
    n = int(np.floor(reach / spacing))
    axis = spacing * np.arange(-n, n + 1)
    points = np.stack(np.meshgrid(*[axis] * dim, indexing="ij"), axis=-1).reshape(-1, dim)
    norm = np.linalg.norm(points, axis=-1)
    keep = norm <= reach + 1e-12
    return points[keep][np.argsort(norm[keep], kind="stable")]


def slot_offsets(w0: np.ndarray, wT: np.ndarray, v0: np.ndarray, vT: np.ndarray,
                 horizon: float, geometry: Geometry, radius: float, *,
                 spacing: float | None = None, reach: float | None = None,
                 obstacle_margin: float | None = None, pair_margin: float | None = None,
                 n_times: int = 201, chunk: int = 512,
                 near: int | None = 32) -> tuple[np.ndarray, int]:
    """Per-drone sin^2 bump offsets that keep every drone clear: prioritised planning.

    The roundabout guess gives every drone the same kind of offset, which cannot route a
    swarm round boxes. Here each drone's path is its Hermite path plus
    ``offset sin^2(pi t / T)``, with the offset taken from a lattice (`spacing`, within
    `reach`), nearest first. Drones are placed one at a time, those whose straight path
    runs deepest into an obstacle or wall first; each takes the smallest offset whose
    whole path (on `n_times` times) keeps `obstacle_margin` from every obstacle and wall
    and ``2 radius + pair_margin`` from every drone already placed. This is prioritised
    planning (as in multi-agent path finding) over a dim-parameter family of paths: it
    gives a collision-free start in one homotopy class, and the training then lowers
    the cost.

    Args:
        w0: Start positions, shape (M, dim).
        wT: Goal positions, shape (M, dim).
        v0: Start velocities, shape (M, dim).
        vT: Goal velocities, shape (M, dim).
        horizon: T.
        geometry: Obstacles and walls (:class:`tsymp_env.geometry.Geometry`).
        radius: Drone radius C_d.
        spacing: Lattice spacing; default `radius`.
        reach: Largest offset; default a quarter of the longest straight-line distance.
        obstacle_margin: Clearance kept from obstacles and walls; default radius / 2.
        pair_margin: Clearance kept between drones; default radius / 4.
        n_times: Times (uniform on [0, T], ends included) at which clearances are checked.
        chunk: Lattice points checked per compiled call.
        near: Each candidate is scored against the placed drones that can come within
            the pair margin of it (those within `reach` + 2 `radius` + `pair_margin` of
            the drone's Hermite path at some time), gathered into `near` slots; with
            more of them, or with None, against every placed drone. The offsets are the
            same either way; `near` only sets the cost of a call.

    Returns:
        The offsets, shape (M, dim), and the number of drones for which no lattice point
        met the margins (these take the offset clear of obstacles with the largest pair
        distance, or failing that the one least inside an obstacle).
    """
    w0, wT, v0, vT = (np.asarray(a, np.float64) for a in (w0, wT, v0, vT))
    m, dim = w0.shape
    spacing = radius if spacing is None else spacing
    if reach is None:
        reach = 0.25 * float(np.max(np.linalg.norm(wT - w0, axis=-1)))
    obstacle_margin = 0.5 * radius if obstacle_margin is None else obstacle_margin
    pair_margin = 0.25 * radius if pair_margin is None else pair_margin
    for name, value in (("spacing", spacing), ("reach", reach)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"`{name}` must be a finite number > 0, got {value!r}")
    if near is not None:
        near = check_int("near", near, minimum=1)
    tau = np.linspace(0.0, 1.0, n_times)
    base_np = hermite_paths(w0, wT, v0, vT, horizon, tau)[0].astype(np.float32)
    base = jnp.asarray(base_np)
    bump = jnp.asarray(np.sin(np.pi * tau) ** 2, jnp.float32)
    lattice = _lattice_offsets(dim, spacing, reach)
    n_chunks = -(-len(lattice) // chunk)
    padded = np.concatenate([lattice, np.repeat(lattice[-1:], n_chunks * chunk - len(lattice), 0)])
    padded = jnp.asarray(padded.reshape(n_chunks, chunk, dim), jnp.float32)

    def free(points: jax.Array) -> jax.Array:  # (..., dim) -> (...) least obstacle/wall clearance
        flat = static_clearances(points.reshape(-1, dim), geometry, radius)
        return flat.reshape(points.shape[:-1])

    @jax.jit
    def score(path: jax.Array, offsets: jax.Array, placed: jax.Array, mask: jax.Array):
        paths = path[None] + offsets[:, None, :] * bump[None, :, None]  # (C, K, dim)
        obstacle = jnp.min(free(paths), axis=-1)
        dist = jnp.linalg.norm(paths[:, None] - placed[None], axis=-1).min(axis=-1)  # (C, M)
        pair = jnp.min(jnp.where(mask[None], dist, jnp.inf), axis=-1)
        ok = (obstacle >= obstacle_margin) & (pair >= 2 * radius + pair_margin)
        # Fallback ranking: clear of obstacles first, then the largest pair distance.
        return ok, jnp.where(obstacle >= obstacle_margin, pair, obstacle - 1e9)

    straight = np.asarray(jax.jit(lambda p: jnp.min(free(p), axis=0))(base))
    order = np.argsort(straight, kind="stable")
    placed = np.zeros((m, n_times, dim), np.float32)
    mask = np.zeros(m, bool)
    offsets = np.zeros((m, dim))
    misses = 0
    # Only placed drones that come within `reach` + 2 radius + pair_margin of drone i's
    # Hermite path at the same time can be within 2 radius + pair_margin of any of its
    # candidates (|offset| <= reach, 0 <= bump <= 1): scoring against those alone gives
    # the same choice (a failing candidate's nearest drone is one of them).
    reach_pairs = np.float32(reach + 2 * radius + pair_margin)
    for i in order:
        gap = np.linalg.norm(base_np[:, i][None] - placed, axis=-1).min(axis=-1)
        relevant = np.flatnonzero(mask & (gap < reach_pairs))
        if near is not None and len(relevant) <= near:
            idx = np.concatenate([relevant, np.zeros(near - len(relevant), int)])
            against, live = placed[idx], np.arange(near) < len(relevant)
        else:
            against, live = placed, mask
        best, best_pair = None, -np.inf
        for c in range(n_chunks):
            ok, pair = (np.asarray(a) for a in score(base[:, i], padded[c], against, live))
            if ok.any():
                best = c * chunk + int(ok.argmax())
                break
            if pair.max() > best_pair:
                best, best_pair = c * chunk + int(pair.argmax()), float(pair.max())
        else:
            misses += 1
        offsets[i] = lattice[best]
        placed[i] = np.asarray(base[:, i]) + lattice[best] * np.asarray(bump)[:, None]
        mask[i] = True
    return offsets, misses
