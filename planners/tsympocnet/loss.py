"""The physics-informed loss (paper eq. (PI_loss), ``ORIGINAL_CODE.md`` section 3).

Each step draws 200 times (198 sorted uniform samples plus 0 and T), interpolates
the latent (y, q) and its right-hand side (y', q') there, applies the network and
gets (x', p') from ONE forward-mode JVP over (y, q, t) with tangents (y', q', 1):

    d/dt phi_t(y(t), q(t)) = Jac_z phi_t (y', q') + d phi_t / dt.

Where the code and the paper differ, the code is followed (its table used it):

- the loss is the *mean squared* residual, mean(|x' - dH/dp|^2) + mean(|p' + dH/dx|^2)
  over times and components (the paper writes sums of unsquared norms);
- a boundary term ``boundary_weight`` (600) times the mean squared error of x(0), x(T)
  is added (about zero for TSympOCNet by construction, active for the PINN);
- H is :meth:`planners.problem.ControlProblem.hamiltonian`: the max-over-constraints
  penalty floored at 0 with the C^1 quadratic branch, componentwise drag.

With ``neighbours=k`` (``TSympOCNetConfig.neighbours``) the penalty takes, at every time
sample, only each drone's k nearest drones (:mod:`planners.tsympocnet.neighbours`); the
default (None) takes every pair, as published.

A :class:`Model` bundles ``init`` and ``trajectory`` so the trainer runs
TSympOCNet and the PINN baseline (:mod:`planners.baselines.pinn`) on the same machinery.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

from planners.problem import ControlProblem
from planners.tsympocnet import network
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.latent import LatentTrajectory, interpolate_latent
from planners.tsympocnet.neighbours import (
    neighbour_constraints,
    neighbour_residuals,
    time_neighbours,
)

__all__ = ["Model", "boundary_error", "hamiltonian_residuals", "physics_loss", "sample_times",
           "tsympocnet_model", "tsympocnet_trajectory", "uniform_times"]

Trajectory = tuple[jax.Array, jax.Array, jax.Array, jax.Array]


@dataclass(frozen=True, kw_only=True, eq=False)
class Model:
    """A trainable trajectory model (static; its functions are pure).

    Args:
        name: "tsympocnet" or "pinn".
        init: key -> parameter pytree. It is compiled as one program: drawn eagerly,
            every array of another shape compiles its own random-number program (about
            1 s each on a 2-core CPU; 3.5-4.7 s for the network at M = 8). On the CPU that
            program is compiled without XLA's backend optimisations (1.7 s instead of
            2.9 s), since it runs once.
        trajectory: (params, latent, t) -> (x, p, x', p'), each (N, n), for times t (N,).
    """

    name: str
    init: Callable[[jax.Array], Any]
    trajectory: Callable[[Any, LatentTrajectory, jax.Array], Trajectory]

    def __post_init__(self) -> None:
        options = ({"xla_backend_optimization_level": 0} if jax.default_backend() == "cpu"
                   else None)
        object.__setattr__(self, "init", jax.jit(self.init, compiler_options=options))


def sample_times(key: jax.Array, n: int, horizon: float, dtype: Any = jnp.float32) -> jax.Array:
    """0, then n - 2 sorted uniform samples of (0, T), then T: shape (n,)."""
    inner = jnp.sort(jax.random.uniform(key, (n - 2,), dtype, 0.0, horizon))
    return jnp.concatenate([jnp.zeros((1,), dtype), inner, jnp.full((1,), horizon, dtype)])


def uniform_times(n: int, horizon: float, dtype: Any = jnp.float32) -> jax.Array:
    """n uniform times from 0 to T."""
    return jnp.linspace(0.0, horizon, n, dtype=dtype)


def tsympocnet_trajectory(params: network.TLSympNetParams, latent: LatentTrajectory,
                          t: jax.Array, horizon: float, activation: str = "swish") -> Trajectory:
    """(x, p, x', p') at times `t` through one JVP over (y, q, t).

    Args:
        params: TL-SympNet parameters.
        latent: The latent solution on its grid.
        t: Times, shape (N,).
        horizon: T.
        activation: Time-MLP activation.

    Returns:
        x, p, x', p', each shape (N, n).
    """
    z, zdot = interpolate_latent(latent, t, horizon)
    n = z.shape[-1] // 2

    def phi(y: jax.Array, q: jax.Array, s: jax.Array) -> tuple[jax.Array, jax.Array]:
        return network.apply(params, y, q, s, horizon, activation)

    (x, p), (xdot, pdot) = jax.jvp(phi, (z[:, :n], z[:, n:], t),
                                   (zdot[:, :n], zdot[:, n:], jnp.ones_like(t)))
    return x, p, xdot, pdot


def tsympocnet_model(problem: ControlProblem, config: TSympOCNetConfig) -> Model:
    """The TSympOCNet model of `problem` with the sizes of `config`."""
    n = problem.state_dim
    dtype = jnp.dtype(config.dtype)

    def init(key: jax.Array) -> network.TLSympNetParams:
        return network.init_tl_sympnet(key, n, n_modules=config.n_modules,
                                       width=config.network_width(n),
                                       hidden=config.mlp_hidden(n),
                                       hidden_layers=config.hidden_layers, dtype=dtype,
                                       drone_width=config.drone_width,
                                       layout=(problem.n_agents, problem.dim))

    def trajectory(params: Any, latent: LatentTrajectory, t: jax.Array) -> Trajectory:
        return tsympocnet_trajectory(params, latent, t, problem.horizon, config.activation)

    return Model(name="tsympocnet", init=init, trajectory=trajectory)


def hamiltonian_residuals(problem: ControlProblem, x: jax.Array, p: jax.Array,
                          xdot: jax.Array, pdot: jax.Array, eps: jax.Array | float,
                          l: jax.Array | float) -> tuple[jax.Array, jax.Array]:
    """x' - dH/dp and p' + dH/dx, each shape (N, n)."""
    field = jax.vmap(problem.hamiltonian_vector_field, in_axes=(0, 0, None, None))
    fx, fp = field(x, p, eps, l)
    return xdot - fx, pdot - fp


def boundary_error(x: jax.Array, latent: LatentTrajectory) -> jax.Array:
    """Mean squared error of x at the first and last time (t = 0 and T) against x0, xT."""
    return 0.5 * (jnp.mean((x[0] - latent.x0) ** 2) + jnp.mean((x[-1] - latent.xT) ** 2))


def physics_loss(model: Model, problem: ControlProblem, params: Any, latent: LatentTrajectory,
                 t: jax.Array, eps: jax.Array | float, l: jax.Array | float,
                 boundary_weight: float, neighbours: int | None = None
                 ) -> tuple[jax.Array, jax.Array]:
    """The training loss at times `t` (t[0] = 0 and t[-1] = T).

    Args:
        model: The trajectory model.
        problem: The control problem.
        params: The model's parameters.
        latent: The latent solution on its grid.
        t: Times, shape (N,).
        eps: Penalty weight.
        l: Penalty width.
        boundary_weight: Weight of the boundary error.
        neighbours: None (every pair) or k: the pair penalty on each drone's k nearest
            drones at each time, found from the current positions without gradient.

    Returns:
        (loss, min_constraint): the scalar loss and the smallest constraint value
        h(x(t)) over the samples (a diagnostic, not differentiated; the closest pair is
        always listed, so it is the same with a neighbour list).
    """
    x, p, xdot, pdot = model.trajectory(params, latent, t)
    if neighbours is None:
        rx, rp = hamiltonian_residuals(problem, x, p, xdot, pdot, eps, l)
        h = jax.vmap(problem.constraints)(jax.lax.stop_gradient(x))
    else:
        lists = time_neighbours(problem, x, neighbours)
        rx, rp = neighbour_residuals(problem, x, p, xdot, pdot, lists, eps, l)
        h = jax.vmap(lambda xi, ni: neighbour_constraints(problem, xi, ni, jnp.inf))(
            jax.lax.stop_gradient(x), lists)
    loss = jnp.mean(rx**2) + jnp.mean(rp**2) + boundary_weight * boundary_error(x, latent)
    h_min = jnp.min(h) if h.shape[-1] else jnp.asarray(jnp.inf, x.dtype)
    return loss, h_min
