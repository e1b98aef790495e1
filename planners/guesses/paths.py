"""One family of paths: the cubic Hermite path plus bumps, and the roundabout offsets."""

from __future__ import annotations

import numpy as np

from planners.guesses.timing import hermite_basis

__all__ = ["bump_basis", "bump_paths", "hermite_paths", "right_normals", "roundabout_offsets",
           "roundabout_paths"]


def hermite_paths(w0: np.ndarray, wT: np.ndarray, v0: np.ndarray, vT: np.ndarray,
                  horizon: float, tau: np.ndarray, *, derivatives: int = 1
                  ) -> tuple[np.ndarray, ...]:
    """Cubic Hermite paths through the boundary states.

    Args:
        w0: Start positions, shape (M, dim).
        wT: Goal positions, shape (M, dim).
        v0: Start velocities, shape (M, dim).
        vT: Goal velocities, shape (M, dim).
        horizon: T.
        tau: Normalised times t / T in [0, 1], shape (K,).
        derivatives: Highest time derivative returned, 1 to 3.

    Returns:
        Positions, velocities and, with `derivatives` 2 or 3, accelerations and the
        (constant) jerk, each shape (K, M, dim).

    Raises:
        ValueError: If `derivatives` is not 1, 2 or 3.
    """
    if derivatives not in (1, 2, 3):
        raise ValueError(f"`derivatives` must be 1, 2 or 3, got {derivatives!r}")
    T, t = horizon, np.asarray(tau, np.float64)[:, None, None]
    h, dh = hermite_basis(t), hermite_basis(t, 1)
    w = h[0] * w0 + h[1] * T * v0 + h[2] * wT + h[3] * T * vT
    v = (dh[0] * w0 + dh[2] * wT) / T + dh[1] * v0 + dh[3] * vT
    out = [w, v]
    for order in range(2, derivatives + 1):
        b = hermite_basis(t, order)
        out.append((b[0] * w0 + b[2] * wT) / T**order + (b[1] * v0 + b[3] * vT) / T**(order - 1))
    return tuple(out)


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


def bump_basis(tau: np.ndarray, shapes: int, horizon: float, order: int = 0) -> np.ndarray:
    """The bump shapes b_j(tau) = sin(j pi tau) sin(pi tau), j = 1 .. `shapes`, or their
    `order`-th time derivative (0, 1 or 2; d/dt = d/dtau / T), shape (shapes, K).

    Every shape and its first derivative vanish at tau = 0 and 1 (b_1 = sin^2(pi tau)).
    """
    j = np.arange(1, shapes + 1, dtype=np.float64)[:, None]
    a = np.pi * np.asarray(tau, np.float64)[None]
    s1, c1, sj, cj = np.sin(a), np.cos(a), np.sin(j * a), np.cos(j * a)
    if order == 0:
        return sj * s1
    if order == 1:
        return np.pi * (j * cj * s1 + sj * c1) / horizon
    if order == 2:
        return np.pi**2 * (2 * j * cj * c1 - (j**2 + 1) * sj * s1) / horizon**2
    raise ValueError(f"`order` must be 0, 1 or 2, got {order!r}")


def bump_paths(w0: np.ndarray, wT: np.ndarray, v0: np.ndarray, vT: np.ndarray,
               horizon: float, tau: np.ndarray, offsets: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Hermite paths plus offsets times bump shapes: the family every guess draws from.

    With offsets of shape (M, dim) the bump is sin^2(pi tau); with shape (J, M, dim) the
    path adds sum_j offsets[j] b_j(tau) (:func:`bump_basis`; offsets[0] is the
    sin^2 one). Every bump and its derivative vanish at both ends, so the boundary
    states hold.

    Args:
        w0: Start positions, shape (M, dim).
        wT: Goal positions, shape (M, dim).
        v0: Start velocities, shape (M, dim).
        vT: Goal velocities, shape (M, dim).
        horizon: T.
        tau: Normalised times t / T in [0, 1], shape (K,).
        offsets: Each drone's offsets, shape (M, dim) or (J, M, dim).

    Returns:
        Positions and velocities, each shape (K, M, dim).
    """
    w, v = hermite_paths(w0, wT, v0, vT, horizon, tau)
    offsets = np.asarray(offsets, np.float64)
    if offsets.ndim == 2:
        offsets = offsets[None]
    shapes = offsets.shape[0]
    return (w + np.einsum("jk,jmd->kmd", bump_basis(tau, shapes, horizon), offsets),
            v + np.einsum("jk,jmd->kmd", bump_basis(tau, shapes, horizon, 1), offsets))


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
