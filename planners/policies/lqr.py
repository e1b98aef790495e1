"""Time-varying LQR gains around a planned trajectory, per drone (block diagonal).

The drag dynamics w' = v, v' = u - k v|v| couple no two drones, so the
linearisation of the environment's step along a plan is block diagonal: one
(2 dim x 2 dim) block per drone. The discrete dynamics are the Jacobians of the
environment's own integrator, :func:`tsymp_env.dynamics.rk4_step`, at the planned
state and held control of every step (one source of truth for the physics):

    dx_{k+1} = A_k dx_k + B_k du_k,   dx = (w - w_plan, v - v_plan) of one drone.

The backward discrete Riccati recursion, batched over drones,

    P_N = Q_T,  K_k = (R + B_k^T P_{k+1} B_k)^{-1} B_k^T P_{k+1} A_k,
    P_k = Q + A_k^T P_{k+1} (A_k - B_k K_k),

gives the gains of u_k = u_plan,k - K_k dx_k. Cost and memory are linear in the
number of drones (100 drones x 200 steps: a fraction of a second).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from tsymp_env.dynamics import rk4_step

__all__ = ["riccati_gains", "step_jacobians", "tracking_gains"]


@functools.partial(jax.jit, static_argnames=("n_substeps",))
def _jacobians(positions: jax.Array, velocities: jax.Array, controls: jax.Array, dt: float,
               drag: float, n_substeps: int) -> tuple[jax.Array, jax.Array]:
    def step(x: jax.Array, u: jax.Array) -> jax.Array:
        d = u.shape[0]
        w, v = rk4_step(x[None, :d], x[None, d:], u[None], dt, drag, n_substeps)
        return jnp.concatenate([w[0], v[0]])

    jac = jax.vmap(jax.vmap(jax.jacfwd(step, argnums=(0, 1))))
    return jac(jnp.concatenate([positions, velocities], -1), controls)


def step_jacobians(positions: np.ndarray, velocities: np.ndarray, controls: np.ndarray,
                   dt: float, drag: float, n_substeps: int = 1,
                   pad_to: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-drone Jacobians of the RK4 step along a trajectory.

    Args:
        positions: Planned positions at the step starts, shape (n_steps, n_agents, dim).
        velocities: Planned velocities at the step starts, shape (n_steps, n_agents, dim).
        controls: Held controls, shape (n_steps, n_agents, dim).
        dt: Step length.
        drag: Drag coefficient k.
        n_substeps: RK4 substeps per step, as in the environment.
        pad_to: Evaluate on this many steps (the last one repeated) and drop the
            padding: re-plans over shrinking horizons then reuse one compilation.

    Returns:
        A: d x_{k+1} / d x_k per drone, shape (n_steps, n_agents, 2 dim, 2 dim).
        B: d x_{k+1} / d u_k per drone, shape (n_steps, n_agents, 2 dim, dim).
    """
    n = positions.shape[0]
    arrays = [np.asarray(a) for a in (positions, velocities, controls)]
    if pad_to is not None and pad_to > n:
        arrays = [np.concatenate([a, np.repeat(a[-1:], pad_to - n, axis=0)]) for a in arrays]
    a, b = _jacobians(*(jnp.asarray(x) for x in arrays), float(dt), float(drag), int(n_substeps))
    return np.asarray(a, np.float64)[:n], np.asarray(b, np.float64)[:n]


def riccati_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray,
                  Q_T: np.ndarray) -> np.ndarray:
    """Backward discrete Riccati recursion, batched over drones.

    Args:
        A: Shape (n_steps, n_agents, n, n).
        B: Shape (n_steps, n_agents, n, m).
        Q: Running state weight, shape (n, n), symmetric positive semi-definite.
        R: Control weight, shape (m, m), symmetric positive definite.
        Q_T: Terminal state weight, shape (n, n).

    Returns:
        Gains K, shape (n_steps, n_agents, m, n).
    """
    n_steps, n_agents, n, m = B.shape
    P = np.broadcast_to(Q_T, (n_agents, n, n)).copy()
    K = np.empty((n_steps, n_agents, m, n))
    for k in range(n_steps - 1, -1, -1):
        a, b = A[k], B[k]
        btp = np.swapaxes(b, -1, -2) @ P
        K[k] = np.linalg.solve(R + btp @ b, btp @ a)
        P = Q + np.swapaxes(a, -1, -2) @ P @ (a - b @ K[k])
        P = 0.5 * (P + np.swapaxes(P, -1, -2))
    return K


def tracking_gains(positions: np.ndarray, velocities: np.ndarray, controls: np.ndarray,
                   dt: float, drag: float, *, q_position: float, q_velocity: float,
                   r: float, terminal_scale: float, n_substeps: int = 1,
                   pad_to: int | None = None) -> np.ndarray:
    """LQR gains along a reference with Q = diag(q_position I, q_velocity I), R = r I.

    Args:
        positions: Reference positions at the step starts, shape (n_steps, n_agents, dim).
        velocities: Reference velocities at the step starts, same shape.
        controls: Reference held controls, same shape.
        dt: Step length.
        drag: Drag coefficient k.
        q_position: Weight of the position error per step, > 0.
        q_velocity: Weight of the velocity error per step, >= 0.
        r: Weight of the control deviation, > 0.
        terminal_scale: Q_T = terminal_scale * diag(q_position I, q_velocity I), >= 0.
        n_substeps: RK4 substeps per step.
        pad_to: See `step_jacobians`.

    Returns:
        Gains K, shape (n_steps, n_agents, dim, 2 dim), acting on (dw, dv) of a drone.
    """
    d = positions.shape[-1]
    A, B = step_jacobians(positions, velocities, controls, dt, drag, n_substeps, pad_to)
    # Weights are per unit time, so the gains barely depend on dt.
    Q = dt * np.diag(np.r_[np.full(d, q_position), np.full(d, q_velocity)])
    R = dt * r * np.eye(d)
    return riccati_gains(A, B, Q, R, terminal_scale * Q / dt)
