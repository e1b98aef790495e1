"""The loss: JVP time derivative and loss gradient against finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from planners.problem import ControlProblem
from planners.tsympocnet import network
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.latent import agent_lqr, hamiltonian_matrix, solve_latent
from planners.tsympocnet.loss import (
    physics_loss,
    sample_times,
    tsympocnet_model,
    tsympocnet_trajectory,
)
from tsymp_env.builtins import make_scenario


@pytest.fixture(autouse=True)
def _x64():
    with jax.enable_x64(True):
        yield


def _random_params(seed, n, scale=0.3):
    rng = np.random.default_rng(seed)
    r = lambda *shape: jnp.asarray(scale * rng.standard_normal(shape))  # noqa: E731
    m, l, h = 4, n, 12
    mlp = network.MLPParams(weights=(r(m, 1, h), r(m, h, h), r(m, h, l)),
                            biases=(r(m, h), r(m, h), r(m, l)))
    return network.TLSympNetParams(K=r(m, l, n), b=r(m, l), mlp=mlp)


def test_jvp_time_derivative_matches_finite_differences():
    s = make_scenario("four_agents")
    prob = ControlProblem.from_scenario(s)
    G = 11
    lat = solve_latent(prob, G, jnp.float64)
    n = prob.state_dim
    params = _random_params(0, n)
    node = 4
    t0 = s.horizon * node / (G - 1)
    x, p, xdot, pdot = jax.jit(
        lambda pr, t: tsympocnet_trajectory(pr, lat, t, s.horizon, "swish"))(
            params, jnp.asarray([t0]))
    # exact latent around t0 (expm), pushed through the network, central differences
    Hm = hamiltonian_matrix(*agent_lqr(2, s.velocity_cost))
    m, d = prob.n_agents, prob.dim
    z0 = np.asarray(lat.z[0])

    def latent_at(t):
        out = np.empty(2 * n)
        for i in range(m):
            idx = np.r_[i * d:(i + 1) * d, m * d + i * d: m * d + (i + 1) * d]
            full = np.r_[idx, n + idx]
            out[full] = scipy.linalg.expm(Hm * t) @ z0[full]
        return out

    apply = jax.jit(lambda pr, y, q, t: network.apply(pr, y, q, t, s.horizon, "swish"))

    def phase(t):
        z = latent_at(t)
        xx, pp = apply(params, z[None, :n], z[None, n:], jnp.asarray([t]))
        return np.concatenate([xx[0], pp[0]])

    h = 1e-5
    fd = (phase(t0 + h) - phase(t0 - h)) / (2 * h)
    np.testing.assert_allclose(np.concatenate([xdot[0], pdot[0]]), fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(np.concatenate([x[0], p[0]]), phase(t0), atol=1e-12)


@pytest.mark.parametrize("name,drag", [
    ("four_agents", 1.0),
    pytest.param("room_swap", 0.0, marks=pytest.mark.slow),
])
def test_loss_gradient_matches_finite_differences(name, drag):
    s = make_scenario(name, drag=drag, **({"n_agents": 8} if name == "room_swap" else {}))
    prob = ControlProblem.from_scenario(s)
    cfg = TSympOCNetConfig(hidden=12, dtype="float64")
    model = tsympocnet_model(prob, cfg)
    lat = solve_latent(prob, 50, jnp.float64)
    params = _random_params(1, prob.state_dim, scale=0.2)
    t = sample_times(jax.random.PRNGKey(0), 30, s.horizon, jnp.float64)
    eps, l = 1e-3, 1e-2  # large enough that the penalty term matters

    loss = jax.jit(lambda pr: physics_loss(model, prob, pr, lat, t, eps, l, 600.0)[0])
    grad = jax.jit(jax.grad(lambda pr: physics_loss(model, prob, pr, lat, t, eps, l, 600.0)[0]))
    g = grad(params)
    rng = np.random.default_rng(2)
    leaves, tree = jax.tree_util.tree_flatten(params)
    v = jax.tree_util.tree_unflatten(tree, [jnp.asarray(rng.standard_normal(a.shape))
                                            for a in leaves])
    h = 1e-6
    plus = jax.tree_util.tree_map(lambda a, b: a + h * b, params, v)
    minus = jax.tree_util.tree_map(lambda a, b: a - h * b, params, v)
    fd = (float(loss(plus)) - float(loss(minus))) / (2 * h)
    exact = sum(float(jnp.vdot(a, b)) for a, b in zip(jax.tree_util.tree_leaves(g),
                                                       jax.tree_util.tree_leaves(v)))
    assert exact == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_sample_times_include_both_ends_sorted():
    t = np.asarray(sample_times(jax.random.PRNGKey(3), 200, 10.0, jnp.float64))
    assert t.shape == (200,) and t[0] == 0.0 and t[-1] == 10.0
    assert np.all(np.diff(t) >= 0)
    t2 = np.asarray(sample_times(jax.random.PRNGKey(4), 200, 10.0, jnp.float64))
    assert not np.allclose(t, t2)  # redrawn with the key
