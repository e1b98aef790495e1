"""The PINN baseline of the paper's section 4.2: two MLPs x(t), p(t), boundary by penalty.

x(t) = MLP_x(t) and p(t) = MLP_p(t), each 1 -> S -> ... -> S -> n (Glorot-normal,
zero biases, the config's activation), on the raw time t in [0, T]; x'(t), p'(t) come
from one forward-mode JVP in t. The input is deliberately not normalised to t / T:
with tau = t / T every time derivative carries a factor 1 / T (0.1 for the room swap),
so the Hamiltonian residual is T^2 times weaker against the boundary penalty and the
fast preset's PINN settled on positions moving at constant speed while its velocity
block started and ended at rest (room_swap M = 8: max |dw/dt - v| = 0.14, position cost
0.0035 below the 0.072 lower bound); on raw t it reaches cost 0.09 - 0.11 (seeds 0, 1;
the number moves with the jax version, see ``docs/planner.md``). It trains on the same
loss (:func:`planners.tsympocnet.loss.physics_loss`: mean squared Hamiltonian residual
plus ``boundary_weight`` times the mean squared boundary error, which here is a real
penalty since nothing holds the ends) and the same trainer as TSympOCNet
(:func:`planners.tsympocnet.trainer.train`); select it with ``method="pinn"`` /
``tsymp plan --method pinn``. The published PINN runs used Adam lr 1e-3
(``ORIGINAL_CODE.md`` section 4): set ``learning_rate``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from planners.problem import ControlProblem
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.latent import LatentTrajectory
from planners.tsympocnet.loss import Model
from planners.tsympocnet.network import MLPParams, init_mlp, mlp

__all__ = ["PINNParams", "pinn_model", "pinn_trajectory"]


class PINNParams(NamedTuple):
    """The two MLPs (each a stack of one)."""

    x: MLPParams
    p: MLPParams


def pinn_trajectory(params: PINNParams, t: jax.Array, horizon: float,
                    activation: str = "tanh") -> tuple[jax.Array, ...]:
    """(x, p, x', p') at times `t` (N,), each (N, n); `horizon` is kept for the API only."""
    del horizon  # the MLPs take the raw time (see the module docstring)

    def f(s: jax.Array) -> tuple[jax.Array, jax.Array]:
        time = s[:, None]
        return mlp(params.x, time, activation)[0], mlp(params.p, time, activation)[0]

    (x, p), (xdot, pdot) = jax.jvp(f, (t,), (jnp.ones_like(t),))
    return x, p, xdot, pdot


def pinn_model(problem: ControlProblem, config: TSympOCNetConfig) -> Model:
    """The PINN of `problem` with the PINN sizes of `config`."""
    n = problem.state_dim
    width = config.pinn_hidden(n)
    sizes = (1,) + (width,) * config.pinn_depth + (n,)
    dtype = jnp.dtype(config.dtype)

    def init(key: jax.Array) -> PINNParams:
        kx, kp = jax.random.split(key)
        return PINNParams(x=init_mlp(kx, sizes, 1, dtype), p=init_mlp(kp, sizes, 1, dtype))

    def trajectory(params: Any, latent: LatentTrajectory, t: jax.Array) -> tuple[jax.Array, ...]:
        del latent  # the PINN has no latent; its boundary comes from the loss's penalty
        return pinn_trajectory(params, t, problem.horizon, config.activation)

    return Model(name="pinn", init=init, trajectory=trajectory)
