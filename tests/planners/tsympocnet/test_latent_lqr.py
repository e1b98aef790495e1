"""Latent LQR: against scipy.linalg.expm, the rest-to-rest cubic, and its own ODE."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from planners.problem import ControlProblem
from planners.tsympocnet.latent import (
    agent_lqr,
    hamiltonian_matrix,
    interpolate_latent,
    solve_latent,
)
from tsymp_env.builtins import make_scenario


def _problem(name="room_swap", velocity_cost=None, first_order=False, **kw):
    s = make_scenario(name, **kw)
    if velocity_cost is not None:
        s = s.replace(velocity_cost=velocity_cost)
    return s, ControlProblem.from_scenario(s, first_order=first_order)


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def test_rest_to_rest_cubic_for_c0():
    s, prob = _problem(n_agents=8)
    lat = solve_latent(prob, 101, jnp.float64)
    t = np.linspace(0, s.horizon, 101)
    tau = t / s.horizon
    w = s.starts + (s.goals - s.starts) * (3 * tau**2 - 2 * tau**3)[:, None, None]
    y = np.asarray(lat.z)[:, : prob.state_dim]
    np.testing.assert_allclose(y[:, :16].reshape(101, 8, 2), w, atol=1e-10)
    # velocity block: the cubic's derivative
    v = (s.goals - s.starts) * ((6 * tau - 6 * tau**2) / s.horizon)[:, None, None]
    np.testing.assert_allclose(y[:, 16:].reshape(101, 8, 2), v, atol=1e-10)


@pytest.mark.parametrize("c", [0.0, 1.0, 2.5])
def test_against_scipy_expm_per_agent(c):
    s, prob = _problem("four_agents", velocity_cost=c)
    lat = solve_latent(prob, 57, jnp.float64)
    Hm = hamiltonian_matrix(*agent_lqr(2, c))
    m, d = prob.n_agents, prob.dim
    z = np.asarray(lat.z)
    n = prob.state_dim
    times = np.linspace(0, s.horizon, 57)
    for i in range(m):
        idx = np.r_[i * d:(i + 1) * d, m * d + i * d: m * d + (i + 1) * d]
        zi = np.concatenate([z[:, idx], z[:, n + idx]], axis=-1)  # (G, 8): y_i, q_i
        for k in (0, 13, 56):
            np.testing.assert_allclose(zi[k], scipy.linalg.expm(Hm * times[k]) @ zi[0],
                                       rtol=1e-9, atol=1e-10)
        # boundary values hold
        np.testing.assert_allclose(zi[-1, :4], np.r_[s.goals[i], s.goal_velocities[i]],
                                   atol=1e-9)
    # the stored right-hand side is Hm z
    np.testing.assert_allclose(np.asarray(lat.zdot)[5, idx], (zi[5] @ Hm.T)[:4], atol=1e-10)


def test_hamiltonian_matrix_velocity_cost_block():
    A, B, Q, R = agent_lqr(2, 3.0)
    Hm = hamiltonian_matrix(A, B, Q, R)
    np.testing.assert_allclose(Hm[:4, 4:], B @ B.T)
    np.testing.assert_allclose(Hm[4:, :4], 3.0 * np.diag([0, 0, 1, 1]))
    np.testing.assert_allclose(Hm[4:, 4:], -A.T)


def test_first_order_latent_is_straight_line():
    s, prob = _problem(n_agents=8, first_order=True)
    lat = solve_latent(prob, 11, jnp.float64)
    tau = np.linspace(0, 1, 11)[:, None]
    y = np.asarray(lat.z)[:, :16]
    np.testing.assert_allclose(y, s.starts.ravel() + tau * (s.goals - s.starts).ravel(),
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(lat.z)[:, 16:],
                               np.broadcast_to((s.goals - s.starts).ravel() / s.horizon,
                                               (11, 16)), atol=1e-12)


def test_interpolation_exact_at_nodes_and_linear_between():
    with jax.enable_x64(True):
        _, prob = _problem(n_agents=8)
        lat = solve_latent(prob, 11, jnp.float64)
        t = jnp.asarray([0.0, 1.0, 1.5, 10.0])
        z, zdot = interpolate_latent(lat, t, 10.0)
        np.testing.assert_allclose(z[0], lat.z[0])
        np.testing.assert_allclose(z[1], lat.z[1])
        np.testing.assert_allclose(z[2], 0.5 * (lat.z[1] + lat.z[2]))
        np.testing.assert_allclose(z[3], lat.z[-1])
        np.testing.assert_allclose(zdot[2], 0.5 * (lat.zdot[1] + lat.zdot[2]))


def test_bad_grid_rejected():
    _, prob = _problem(n_agents=8)
    with pytest.raises(ValueError, match="n_grid"):
        solve_latent(prob, 1)
