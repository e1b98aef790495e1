"""Point-mass drone dynamics with quadratic drag, and the RK4 step (pure JAX).

State layout (one layout, used everywhere): per drone a position w and a
velocity v, each of shape (n_agents, dim). The flat global state is
``x = (positions.ravel(), velocities.ravel())`` of size 2 * n_agents * dim,
agent-major inside each block (see :func:`flatten_state`).

Dynamics: w' = v, v' = u + wind - k v * |v|, with |v| taken componentwise, as in
the published code.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["acceleration", "flatten_state", "rk4_step", "unflatten_state"]


def acceleration(velocities: jax.Array, controls: jax.Array, drag: float) -> jax.Array:
    """v' = u - k v * |v| (componentwise |v|).

    Args:
        velocities: Shape (..., dim).
        controls: Shape (..., dim).
        drag: Drag coefficient k >= 0.
    """
    return controls - drag * velocities * jnp.abs(velocities)


def rk4_step(positions: jax.Array, velocities: jax.Array, controls: jax.Array, dt: float,
             drag: float, n_substeps: int = 1) -> tuple[jax.Array, jax.Array]:
    """Advances the state by `dt` under a zero-order-hold control with classical RK4.

    Args:
        positions: Shape (n_agents, dim).
        velocities: Shape (n_agents, dim).
        controls: Acceleration u held over the step (include any wind), shape (n_agents, dim).
        dt: Step length.
        drag: Drag coefficient k.
        n_substeps: Number of RK4 substeps of length dt / n_substeps (a Python int).

    Returns:
        (positions, velocities) at t + dt.
    """
    h = dt / n_substeps

    def f(w: jax.Array, v: jax.Array) -> tuple[jax.Array, jax.Array]:
        return v, acceleration(v, controls, drag)

    def substep(_: int, wv: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        w, v = wv
        k1w, k1v = f(w, v)
        k2w, k2v = f(w + 0.5 * h * k1w, v + 0.5 * h * k1v)
        k3w, k3v = f(w + 0.5 * h * k2w, v + 0.5 * h * k2v)
        k4w, k4v = f(w + h * k3w, v + h * k3v)
        return (w + h / 6.0 * (k1w + 2 * k2w + 2 * k3w + k4w),
                v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v))

    if n_substeps == 1:
        return substep(0, (positions, velocities))
    return jax.lax.fori_loop(0, n_substeps, substep, (positions, velocities))


def flatten_state(positions: jax.Array, velocities: jax.Array) -> jax.Array:
    """x = (all positions, agent-major; then all velocities), shape (..., 2 n_agents dim)."""
    lead = positions.shape[:-2]
    return jnp.concatenate([positions.reshape(*lead, -1), velocities.reshape(*lead, -1)], -1)


def unflatten_state(x: jax.Array, n_agents: int, dim: int) -> tuple[jax.Array, jax.Array]:
    """Inverse of `flatten_state`: (positions, velocities), each (..., n_agents, dim)."""
    lead = x.shape[:-1]
    half = n_agents * dim
    return (x[..., :half].reshape(*lead, n_agents, dim),
            x[..., half:].reshape(*lead, n_agents, dim))
