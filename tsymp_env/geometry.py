"""Signed clearances between drones, obstacles and walls (pure JAX functions).

Every function returns clearances in physical units: positive when free,
zero on contact, negative when overlapping. Drones are balls of radius
``radius`` (C_d) centred at their positions. These are the constraint
functions h(x) >= 0 of the planners and the collision checks of the
environment: one implementation serves both.

All functions are differentiable with finite gradients at zero distance
(the double-``where`` trick around square roots) and work under ``jax.jit``
and ``jax.vmap``. Pair checks are vectorised (no Python loop over agents).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Clearances",
    "Geometry",
    "agent_clearances",
    "all_clearances",
    "box_clearances",
    "circle_clearances",
    "clearances_numpy",
    "nearest_obstacle",
    "obstacle_clearances",
    "pair_clearance_matrix",
    "pair_clearances",
    "safe_norm",
    "segment_clearances",
    "static_clearances",
    "wall_clearances",
]


class Geometry(NamedTuple):
    """Obstacles and walls as arrays (a pytree; absent kinds have zero rows).

    Attributes:
        circle_centers: Circle/sphere centres, shape (n_circles, dim).
        circle_radii: Circle radii C_o, shape (n_circles,).
        segment_starts: Segment first ends, shape (n_segments, dim).
        segment_ends: Segment second ends, shape (n_segments, dim).
        segment_half_widths: Wall half-thickness, shape (n_segments,).
        box_lows: Box lower corners, shape (n_boxes, dim).
        box_highs: Box upper corners, shape (n_boxes, dim).
        room: Per-axis wall bounds, shape (dim, 2), or None for no walls.
    """

    circle_centers: Any
    circle_radii: Any
    segment_starts: Any
    segment_ends: Any
    segment_half_widths: Any
    box_lows: Any
    box_highs: Any
    room: Any

    @classmethod
    def from_obstacles(cls, obstacles: Sequence[Any], room: Any, dim: int) -> Geometry:
        """Collects `Circle`, `Segment` and `Box` objects (see `tsymp_env.scenario`)."""
        def stack(items: list[np.ndarray], width: int | None) -> np.ndarray:
            shape = (0,) if width is None else (0, width)
            return np.array(items, dtype=np.float64) if items else np.zeros(shape)

        kinds = {name: [o for o in obstacles if type(o).__name__ == name]
                 for name in ("Circle", "Segment", "Box")}
        c, s, b = kinds["Circle"], kinds["Segment"], kinds["Box"]
        return cls(
            circle_centers=stack([o.center for o in c], dim),
            circle_radii=stack([o.radius for o in c], None),
            segment_starts=stack([o.start for o in s], dim),
            segment_ends=stack([o.end for o in s], dim),
            segment_half_widths=stack([o.half_width for o in s], None),
            box_lows=stack([o.low for o in b], dim),
            box_highs=stack([o.high for o in b], dim),
            room=None if room is None else np.asarray(room, dtype=np.float64),
        )

    @property
    def n_obstacles(self) -> int:
        """Number of obstacles (circles, segments and boxes)."""
        return int(self.circle_radii.shape[0] + self.segment_half_widths.shape[0]
                   + self.box_lows.shape[0])


class Clearances(NamedTuple):
    """All signed clearances of one configuration.

    Attributes:
        pairs: Drone-drone clearances |w_i - w_j| - 2 C_d for i < j, shape (n_pairs,).
        obstacles: Drone-obstacle clearances, shape (n_agents, n_obstacles), columns
            ordered circles, then segments, then boxes.
        walls: Drone-wall clearances, shape (n_agents, 2 dim) (low walls, then high
            walls), or shape (n_agents, 0) without a room.
    """

    pairs: Any
    obstacles: Any
    walls: Any


def safe_norm(x: jax.Array, axis: int = -1) -> jax.Array:
    """Euclidean norm with a finite (zero) gradient at the origin."""
    sq = jnp.sum(x * x, axis=axis)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def pair_clearance_matrix(positions: jax.Array, radius: float) -> jax.Array:
    """Drone-drone clearances as a matrix with +inf on the diagonal.

    Args:
        positions: Drone centres, shape (n_agents, dim).
        radius: Drone radius C_d.

    Returns:
        Clearances |w_i - w_j| - 2 C_d, shape (n_agents, n_agents).
    """
    m = positions.shape[0]
    dist = safe_norm(positions[:, None, :] - positions[None, :, :])
    return jnp.where(jnp.eye(m, dtype=bool), jnp.inf, dist - 2.0 * radius)


def pair_clearances(positions: jax.Array, radius: float) -> jax.Array:
    """Drone-drone clearances for every pair i < j.

    Args:
        positions: Drone centres, shape (n_agents, dim).
        radius: Drone radius C_d.

    Returns:
        |w_i - w_j| - 2 C_d in `numpy.triu_indices(n_agents, 1)` order, shape (n_pairs,).
    """
    i, j = np.triu_indices(positions.shape[0], 1)
    return safe_norm(positions[i] - positions[j]) - 2.0 * radius


def circle_clearances(positions: jax.Array, centers: jax.Array, radii: jax.Array,
                      radius: float) -> jax.Array:
    """Drone-circle (sphere) clearances |w - c| - C_o - C_d, shape (n_agents, n_circles)."""
    return safe_norm(positions[:, None, :] - centers[None, :, :]) - radii[None, :] - radius


def segment_clearances(positions: jax.Array, starts: jax.Array, ends: jax.Array,
                       half_widths: jax.Array, radius: float) -> jax.Array:
    """Drone-segment clearances: distance to the segment minus half-width minus C_d.

    The end caps are round (the wall is a capsule). Degenerate segments (start == end)
    are points.

    Returns:
        Clearances, shape (n_agents, n_segments).
    """
    d = ends - starts  # (S, dim)
    dd = jnp.sum(d * d, axis=-1)
    rel = positions[:, None, :] - starts[None, :, :]  # (M, S, dim)
    s = jnp.sum(rel * d[None], axis=-1) / jnp.where(dd > 0, dd, 1.0)[None]
    s = jnp.clip(s, 0.0, 1.0)
    closest = starts[None] + s[..., None] * d[None]
    return safe_norm(positions[:, None, :] - closest) - half_widths[None, :] - radius


def box_clearances(positions: jax.Array, lows: jax.Array, highs: jax.Array,
                   radius: float) -> jax.Array:
    """Drone-box clearances: exact signed Euclidean distance to the box minus C_d.

    Outside, the distance to the nearest point of the box (edges and corners
    included); inside, minus the distance to the nearest face.

    Returns:
        Clearances, shape (n_agents, n_boxes).
    """
    q = jnp.maximum(lows[None] - positions[:, None, :], positions[:, None, :] - highs[None])
    outside = safe_norm(jnp.maximum(q, 0.0))
    inside = jnp.minimum(jnp.max(q, axis=-1), 0.0)
    return outside + inside - radius


def wall_clearances(positions: jax.Array, room: jax.Array | None, radius: float) -> jax.Array:
    """Drone-wall clearances (w - low - C_d, then high - w - C_d per axis).

    Args:
        positions: Drone centres, shape (n_agents, dim).
        room: Wall bounds, shape (dim, 2), or None.
        radius: Drone radius C_d.

    Returns:
        Clearances, shape (n_agents, 2 dim), or (n_agents, 0) when `room` is None.
    """
    dtype = jax.dtypes.canonicalize_dtype(positions.dtype)  # NumPy float64 without x64
    if room is None:
        return jnp.zeros((positions.shape[0], 0), dtype=dtype)
    room = jnp.asarray(room, dtype=dtype)
    return jnp.concatenate([positions - room[:, 0] - radius, room[:, 1] - positions - radius],
                           axis=-1)


def obstacle_clearances(positions: jax.Array, geometry: Geometry, radius: float) -> jax.Array:
    """Clearances to every obstacle, columns circles, segments, boxes: (n_agents, n_obstacles)."""
    g = geometry
    parts = []
    if g.circle_radii.shape[0]:
        parts.append(circle_clearances(positions, g.circle_centers, g.circle_radii, radius))
    if g.segment_half_widths.shape[0]:
        parts.append(segment_clearances(positions, g.segment_starts, g.segment_ends,
                                        g.segment_half_widths, radius))
    if g.box_lows.shape[0]:
        parts.append(box_clearances(positions, g.box_lows, g.box_highs, radius))
    if not parts:
        return jnp.zeros((positions.shape[0], 0),
                         dtype=jax.dtypes.canonicalize_dtype(positions.dtype))
    return jnp.concatenate(parts, axis=-1)


def all_clearances(positions: jax.Array, geometry: Geometry, radius: float) -> Clearances:
    """Every clearance of a configuration.

    Args:
        positions: Drone centres, shape (n_agents, dim).
        geometry: Obstacles and walls.
        radius: Drone radius C_d.
    """
    return Clearances(
        pairs=pair_clearances(positions, radius),
        obstacles=obstacle_clearances(positions, geometry, radius),
        walls=wall_clearances(positions, geometry.room, radius),
    )


def static_clearances(positions: jax.Array, geometry: Geometry, radius: float) -> jax.Array:
    """Each point's smallest clearance to any obstacle or wall (other drones ignored).

    Args:
        positions: Drone centres, shape (n_points, dim).
        geometry: Obstacles and walls.
        radius: Drone radius C_d.

    Returns:
        Shape (n_points,); +inf where there is no obstacle and no wall.
    """
    h = jnp.concatenate([obstacle_clearances(positions, geometry, radius),
                         wall_clearances(positions, geometry.room, radius)], axis=-1)
    if not h.shape[-1]:
        return jnp.full(positions.shape[0], jnp.inf, jax.dtypes.canonicalize_dtype(h.dtype))
    return jnp.min(h, axis=-1)


def agent_clearances(positions: jax.Array, geometry: Geometry, radius: float) -> jax.Array:
    """Each drone's smallest clearance to any other drone, obstacle or wall.

    Returns:
        Shape (n_agents,); +inf for a lone drone in free space.
    """
    parts = [pair_clearance_matrix(positions, radius),
             obstacle_clearances(positions, geometry, radius),
             wall_clearances(positions, geometry.room, radius)]
    return jnp.min(jnp.concatenate(parts, axis=-1), axis=-1)


def nearest_obstacle(positions: jax.Array, geometry: Geometry, radius: float,
                     active: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """Clearance and unit direction to the nearest obstacle or wall of each drone.

    The direction is minus the gradient of that clearance with respect to the
    drone's position: a unit vector pointing from the drone towards the obstacle.

    Args:
        positions: Drone centres, shape (n_agents, dim).
        geometry: Obstacles and walls.
        radius: Drone radius C_d.
        active: Which obstacles are present, bool (n_obstacles,) in the column order of
            `obstacle_clearances`; None for all (walls are always present).

    Returns:
        clearance: Shape (n_agents,), +inf when there are no obstacles or walls.
        direction: Shape (n_agents, dim), zero when there are none.
    """
    def per_agent(w: jax.Array) -> jax.Array:
        c = jnp.concatenate([obstacle_clearances(w[None], geometry, radius),
                             wall_clearances(w[None], geometry.room, radius)], axis=-1)
        return c[0]

    n = per_agent(positions[0]).shape[0]
    if n == 0:
        return (jnp.full(positions.shape[0], jnp.inf, dtype=positions.dtype),
                jnp.zeros_like(positions))
    values = jax.vmap(per_agent)(positions)  # (M, n)
    jac = jax.vmap(jax.jacrev(per_agent))(positions)  # (M, n, dim)
    if active is not None:
        walls = jnp.ones(n - active.shape[0], bool)
        values = jnp.where(jnp.concatenate([active, walls])[None, :], values, jnp.inf)
    k = jnp.argmin(values, axis=-1)
    clearance = jnp.take_along_axis(values, k[:, None], axis=-1)[:, 0]
    direction = -jnp.take_along_axis(jac, k[:, None, None], axis=1)[:, 0]
    if active is not None:  # nothing present: +inf and no direction
        direction = jnp.where(jnp.isfinite(clearance)[:, None], direction, 0.0)
    return clearance, direction


@jax.jit
def _clearances_and_matrix(positions: jax.Array, geometry: Geometry,
                           radius: float) -> tuple[Clearances, jax.Array]:
    # One compiled program per shape: op-by-op dispatch compiled every primitive
    # separately and made each new scenario's validation take seconds.
    return all_clearances(positions, geometry, radius), pair_clearance_matrix(positions, radius)


def clearances_numpy(positions: np.ndarray, geometry: Geometry, radius: float) -> dict[str, Any]:
    """`all_clearances` as numpy arrays, plus the pair matrix (for validation and reports)."""
    c, matrix = _clearances_and_matrix(jnp.asarray(np.asarray(positions)), geometry, radius)
    return {"pairs": np.asarray(c.pairs), "obstacles": np.asarray(c.obstacles),
            "walls": np.asarray(c.walls), "pair_matrix": np.asarray(matrix)}
