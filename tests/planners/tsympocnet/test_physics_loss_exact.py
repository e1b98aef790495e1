"""The physics loss at an exact solution is zero, and off it takes the value worked out by
hand (free double integrator, k = 0: the rest-to-rest cubic and its costate)."""

from __future__ import annotations

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.problem import ControlProblem
from planners.tsympocnet.loss import Model, physics_loss
from tsymp_env.scenario import Scenario

T = 10.0
FREE = Scenario(name="free", dim=2, horizon=T, radius=0.05, room=None,
                starts=[[-0.5, 0.5]], goals=[[0.5, -0.25]])


def cubic_model(dw: float = 0.0, dv: float = 0.0) -> Model:
    """x = (w, v), p = (p_w, p_v) of w = w0 + D (3 tau^2 - 2 tau^3), u = p_v, p_w' = 0,
    p_v' = -p_w; positions shifted by `dw`, velocities by `dv` (derivatives unchanged)."""
    w0, delta = jnp.asarray(FREE.starts[0]), jnp.asarray(FREE.goals[0] - FREE.starts[0])

    def trajectory(params, latent, t):
        tau = (t / T)[:, None]
        w = w0 + delta * (3 * tau**2 - 2 * tau**3) + dw
        v = delta * (6 * tau - 6 * tau**2) / T + dv
        u = delta * (6 - 12 * tau) / T**2
        pw = jnp.broadcast_to(12 * delta / T**3, u.shape)
        x, p = jnp.concatenate([w, v], 1), jnp.concatenate([pw, u], 1)
        xdot = jnp.concatenate([delta * (6 * tau - 6 * tau**2) / T, u], 1)
        pdot = jnp.concatenate([jnp.zeros_like(u), -pw], 1)
        return x, p, xdot, pdot

    return Model(name="cubic", init=lambda key: None, trajectory=trajectory)


@pytest.fixture(scope="module")
def setting():
    problem = ControlProblem.from_scenario(FREE)
    latent = SimpleNamespace(x0=jnp.asarray(problem.x0), xT=jnp.asarray(problem.xT))
    return problem, latent, jnp.linspace(0.0, T, 33)


def _loss(setting, bw: float, dw: float = 0.0, dv: float = 0.0):
    """The physics loss of the shifted cubic, jitted (one compilation, not one per operation)."""
    problem, latent, t = setting
    return jax.jit(lambda t: physics_loss(cubic_model(dw, dv), problem, None, latent, t, 1e-3,
                                          1e-3, bw))(t)


def test_physics_loss_vanishes_at_the_exact_solution(setting):
    loss, h_min = _loss(setting, 7.0)
    assert float(loss) < 1e-12
    assert float(h_min) == np.inf  # no constraint at all


@pytest.mark.parametrize("c", [0.01, 0.1])
def test_physics_loss_off_the_solution_is_the_hand_computed_value(setting, c):
    """Positions shifted by c: only the boundary term, bw ((2 c^2 / 4) + (2 c^2 / 4)) / 2.
    Velocities shifted by c as well: x' - dH/dp = -c on the position rows (half of the
    four entries) adds c^2 / 2, and the boundary error doubles."""
    bw = 7.0
    loss, _ = _loss(setting, bw, dw=c)
    assert float(loss) == pytest.approx(bw * c**2 / 2, rel=1e-4)
    loss, _ = _loss(setting, bw, dw=c, dv=c)
    assert float(loss) == pytest.approx(c**2 / 2 + bw * c**2, rel=1e-4)
