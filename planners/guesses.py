"""Initial guesses from one family of paths: the cubic Hermite path plus a sin^2 bump.

Every drone flies the cubic Hermite path between its boundary states plus an offset
times sin^2(pi t / T) (:func:`bump_paths`). Two ways to pick the offsets:

- the "roundabout" (:func:`roundabout_paths`, shared by the IPOPT baseline and
  TSympOCNet): every drone to its right by ``amplitude`` times its straight-line
  distance. When all drones cross the middle of a room at once (the room swap), this
  turns the head-on jam into one rotating flow: issue #4 measured that IPOPT converged
  from it every time, and from a perturbed straight line often not;
- the "slots" (:func:`slot_offsets`): prioritised planning, drone by drone, over lattice
  offsets that keep every path clear of the obstacles and of the drones placed before
  it (the 3-D swarm's guess).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from tsymp_env.geometry import Geometry, static_clearances

__all__ = ["bump_paths", "hermite_paths", "right_normals", "roundabout_offsets", "roundabout_paths",
           "slot_offsets"]


def hermite_paths(w0: np.ndarray, wT: np.ndarray, v0: np.ndarray, vT: np.ndarray,
                  horizon: float, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite paths through the boundary states.

    Args:
        w0, wT, v0, vT: Start/goal positions and velocities, each shape (M, dim).
        horizon: T.
        tau: Normalised times t / T in [0, 1], shape (K,).

    Returns:
        Positions and velocities, each shape (K, M, dim).
    """
    T, t = horizon, np.asarray(tau, np.float64)[:, None, None]
    h = (2 * t**3 - 3 * t**2 + 1, t**3 - 2 * t**2 + t, -2 * t**3 + 3 * t**2, t**3 - t**2)
    dh = (6 * t**2 - 6 * t, 3 * t**2 - 4 * t + 1, -6 * t**2 + 6 * t, 3 * t**2 - 2 * t)
    w = h[0] * w0 + h[1] * T * v0 + h[2] * wT + h[3] * T * vT
    v = (dh[0] * w0 + dh[2] * wT) / T + dh[1] * v0 + dh[3] * vT
    return w, v


def right_normals(delta: np.ndarray) -> np.ndarray:
    """Unit vectors to the right of each direction `delta` (M, dim), dim 2 or 3.

    In 3-D "right" is delta x e_z (delta x e_x for vertical directions); a zero
    direction gets a zero normal.
    """
    delta = np.asarray(delta, np.float64)
    if delta.shape[-1] == 2:
        right = np.stack([delta[:, 1], -delta[:, 0]], axis=-1)
    else:
        right = np.cross(delta, np.array([0.0, 0.0, 1.0]))
        vertical = np.linalg.norm(right, axis=-1) < 1e-9 * (1 + np.linalg.norm(delta, axis=-1))
        right[vertical] = np.cross(delta[vertical], np.array([1.0, 0.0, 0.0]))
    norm = np.linalg.norm(right, axis=-1, keepdims=True)
    return np.where(norm > 0, right / np.where(norm > 0, norm, 1.0), 0.0)


def bump_paths(w0: np.ndarray, wT: np.ndarray, v0: np.ndarray, vT: np.ndarray,
               horizon: float, tau: np.ndarray, offsets: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Hermite paths plus ``offsets sin^2(pi tau)``: the family both guesses draw from.

    The bump and its derivative vanish at both ends, so the boundary states hold.

    Args:
        w0, wT, v0, vT: Start/goal positions and velocities, each shape (M, dim).
        horizon: T.
        tau: Normalised times t / T in [0, 1], shape (K,).
        offsets: Each drone's offset at mid-flight, shape (M, dim).

    Returns:
        Positions and velocities, each shape (K, M, dim).
    """
    t = np.asarray(tau, np.float64)[:, None, None]
    w, v = hermite_paths(w0, wT, v0, vT, horizon, tau)
    offsets = np.asarray(offsets, np.float64)[None]
    return (w + offsets * np.sin(np.pi * t) ** 2,
            v + offsets * np.pi / horizon * np.sin(2 * np.pi * t))


def roundabout_offsets(w0: np.ndarray, wT: np.ndarray, amplitude: float = 0.25,
                       seed: int = 0) -> np.ndarray:
    """The roundabout's mid-flight offsets: amplitude |wT - w0| to each drone's right.

    With `seed` > 0 each drone's amplitude is scaled by a factor drawn from U(0.5, 1.5).

    Returns:
        Offsets, shape (M, dim).
    """
    if not np.isfinite(amplitude) or amplitude < 0:
        raise ValueError(f"`amplitude` must be a finite number >= 0, got {amplitude!r}")
    delta = np.asarray(wT) - np.asarray(w0)
    scale = amplitude * np.linalg.norm(delta, axis=-1)
    if seed:
        scale = scale * np.random.default_rng(seed).uniform(0.5, 1.5, scale.shape)
    return scale[:, None] * right_normals(delta)


def roundabout_paths(w0: np.ndarray, wT: np.ndarray, v0: np.ndarray, vT: np.ndarray,
                     horizon: float, tau: np.ndarray, amplitude: float = 0.25,
                     seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Hermite paths offset to the right by amplitude |wT - w0| sin^2(pi tau)
    (:func:`roundabout_offsets`).

    Returns:
        Positions and velocities, each shape (K, M, dim).
    """
    return bump_paths(w0, wT, v0, vT, horizon, tau, roundabout_offsets(w0, wT, amplitude, seed))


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
                 n_times: int = 201, chunk: int = 512) -> tuple[np.ndarray, int]:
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
        w0, wT, v0, vT: Start/goal positions and velocities, each shape (M, dim).
        horizon: T.
        geometry: Obstacles and walls (:class:`tsymp_env.geometry.Geometry`).
        radius: Drone radius C_d.
        spacing: Lattice spacing; default `radius`.
        reach: Largest offset; default a quarter of the longest straight-line distance.
        obstacle_margin: Clearance kept from obstacles and walls; default radius / 2.
        pair_margin: Clearance kept between drones; default radius / 4.
        n_times: Times (uniform on [0, T], ends included) at which clearances are checked.
        chunk: Lattice points checked per compiled call.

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
    tau = np.linspace(0.0, 1.0, n_times)
    base = jnp.asarray(hermite_paths(w0, wT, v0, vT, horizon, tau)[0], jnp.float32)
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
    for i in order:
        best, best_pair = None, -np.inf
        for c in range(n_chunks):
            ok, pair = (np.asarray(a) for a in score(base[:, i], padded[c], placed, mask))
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
