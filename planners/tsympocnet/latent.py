"""The latent LQR solution of TSympOCNet (paper section 3.2.1, ``ORIGINAL_CODE.md`` section 2).

Per agent the latent problem is the LQR with A = Jf(0), B, Q = 1/2 Hess F(0),
R = 1/2 Hess G*(0) of the running cost 1/2|u|^2 + 1/2 c|v|^2, i.e. the latent
Hamiltonian

    H~(y, q) = q.A y + (B^T q).R (B^T q) - y.Q y
             = q.A y + 1/2|B^T q|^2 - c/2 |v|^2,

whose Hamiltonian matrix (y' = dH~/dq, q' = -dH~/dy) is

    Hm = [[A, 2 B R B^T], [2 Q, -A^T]] = [[A, B B^T], [c diag(0, I), -A^T]].

The paper writes the LQR sign convention [[A, -B R^-1 B^T], [-Q, -A^T]]; the code's
convention above matches the Hamiltonian of :mod:`planners.problem` (p = +dJ/dx of
the maximised form), so it is used here. Drag does not enter (its Jacobian at
v = 0 is zero). For the first-order warm-up problem A = 0, B = I, Q = 0.

q0 solves y(T) = [I 0] expm(Hm T) (x0, q0): q0 = Phi12^-1 (xT - Phi11 x0). The
trajectory z(t) = expm(Hm t) z0 is evaluated exactly (``scipy.linalg.expm``, float64)
on a uniform grid, with its right-hand side z' = Hm z; sampled times are linearly
interpolated (the paper's operator I^t; interpolating z' equals Hm applied to the
interpolated z because the map is linear).

Global layout (:mod:`tsymp_env.dynamics`): x = (all positions, all velocities),
agent-major inside each block; p the same; z = (x, p).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from planners.problem import ControlProblem
from tsymp_env.checks import check_int

__all__ = ["LatentTrajectory", "agent_lqr", "hamiltonian_matrix", "interpolate_latent",
           "solve_latent"]


class LatentTrajectory(NamedTuple):
    """The latent solution on a uniform grid (a pytree; traced data of the trainer).

    Attributes:
        z: (y, q) on the grid, shape (G, 2 n), global layout.
        zdot: The latent ODE right-hand side Hm z on the grid, shape (G, 2 n).
        x0: Initial state, shape (n,).
        xT: Final state, shape (n,).
    """

    z: jax.Array
    zdot: jax.Array
    x0: jax.Array
    xT: jax.Array


def agent_lqr(dim: int, velocity_cost: float, first_order: bool = False
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, Q, R) of one agent's latent LQR.

    Args:
        dim: Spatial dimension d.
        velocity_cost: Weight c of 1/2 c|v|^2 (ignored for the first-order problem).
        first_order: w' = u (state w only) instead of w' = v, v' = u.

    Returns:
        A (d_x, d_x), B (d_x, d), Q (d_x, d_x), R (d, d) with d_x = d or 2 d.
    """
    eye, zero = np.eye(dim), np.zeros((dim, dim))
    R = 0.5 * eye  # 1/2 Hess of G*(B^T p) = 1/2 |B^T p|^2
    if first_order:
        return zero, eye, zero, R
    A = np.block([[zero, eye], [zero, zero]])
    B = np.vstack([zero, eye])
    Q = 0.5 * velocity_cost * np.block([[zero, zero], [zero, eye]])
    return A, B, Q, R


def hamiltonian_matrix(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Hm = [[A, 2 B R B^T], [2 Q, -A^T]], shape (2 d_x, 2 d_x)."""
    return np.block([[A, 2.0 * B @ R @ B.T], [2.0 * Q, -A.T]])


def _per_agent(x: np.ndarray, n_agents: int, dim: int, order: int) -> np.ndarray:
    """Global layout (order * M * d,) -> per-agent rows (M, order * d)."""
    return x.reshape(order, n_agents, dim).transpose(1, 0, 2).reshape(n_agents, order * dim)


def _to_global(rows: np.ndarray, n_agents: int, dim: int, order: int) -> np.ndarray:
    """Per-agent rows (..., M, order * d) -> global layout (..., order * M * d)."""
    lead = rows.shape[:-2]
    r = rows.reshape(*lead, n_agents, order, dim)
    return np.moveaxis(r, -2, -3).reshape(*lead, order * n_agents * dim)


def solve_latent(problem: ControlProblem, n_grid: int = 1000,
                 dtype: jnp.dtype | str = jnp.float32) -> LatentTrajectory:
    """The latent solution of `problem` on `n_grid` uniform points of [0, T].

    Computed in float64 with numpy/scipy (a precomputation outside the trained
    program), then cast to `dtype`.

    Raises:
        ValueError: If `n_grid` < 2.
    """
    n_grid = check_int("n_grid", n_grid, minimum=2)
    m, d, T = problem.n_agents, problem.dim, problem.horizon
    order = 1 if problem.first_order else 2
    Hm = hamiltonian_matrix(*agent_lqr(d, problem.velocity_cost, problem.first_order))
    dx = order * d
    x0 = _per_agent(np.asarray(problem.x0, np.float64), m, d, order)
    xT = _per_agent(np.asarray(problem.xT, np.float64), m, d, order)
    phi = scipy.linalg.expm(Hm * T)
    q0 = np.linalg.solve(phi[:dx, dx:], (xT - x0 @ phi[:dx, :dx].T).T).T  # (M, d_x)
    z0 = np.concatenate([x0, q0], axis=-1)  # (M, 2 d_x)
    times = np.linspace(0.0, T, n_grid)
    props = scipy.linalg.expm(times[:, None, None] * Hm[None])  # (G, 2 d_x, 2 d_x)
    z = np.einsum("gij,mj->gmi", props, z0)
    zdot = z @ Hm.T
    y_, q_ = z[..., :dx], z[..., dx:]
    yd_, qd_ = zdot[..., :dx], zdot[..., dx:]
    glob = lambda a: _to_global(a, m, d, order)  # noqa: E731
    z_g = np.concatenate([glob(y_), glob(q_)], axis=-1)
    zd_g = np.concatenate([glob(yd_), glob(qd_)], axis=-1)
    # The exact boundary values (expm round-off stays below 1e-12 in float64).
    z_g[0, : problem.state_dim] = problem.x0
    z_g[-1, : problem.state_dim] = problem.xT
    cast = lambda a: jnp.asarray(a, dtype=dtype)  # noqa: E731
    return LatentTrajectory(z=cast(z_g), zdot=cast(zd_g), x0=cast(problem.x0),
                            xT=cast(problem.xT))


def interpolate_latent(latent: LatentTrajectory, t: jax.Array,
                       horizon: float) -> tuple[jax.Array, jax.Array]:
    """Linear interpolation of the latent grid at times `t`.

    Args:
        latent: The latent solution on its uniform grid.
        t: Times in [0, T], shape (N,).
        horizon: T.

    Returns:
        z(t) and z'(t), each shape (N, 2 n).
    """
    g = latent.z.shape[0]
    s = jnp.clip(t / horizon, 0.0, 1.0) * (g - 1)
    i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, g - 2)
    w = (s - i)[:, None].astype(latent.z.dtype)
    z = (1 - w) * latent.z[i] + w * latent.z[i + 1]
    zdot = (1 - w) * latent.zdot[i] + w * latent.zdot[i + 1]
    return z, zdot
