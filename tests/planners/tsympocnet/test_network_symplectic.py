"""TL-SympNet: every module symplectic, inverse round trip, boundary preservation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.tsympocnet import network


def _random_params(seed, n, m=4, l=None, scale=1.0):
    """Random (not near-identity) parameters: K, b and MLP weights all O(scale)."""
    l = n if l is None else l
    rng = np.random.default_rng(seed)
    r = lambda *shape: jnp.asarray(scale * rng.standard_normal(shape))  # noqa: E731
    mlp = network.MLPParams(weights=(r(m, 1, 16), r(m, 16, 16), r(m, 16, l)),
                            biases=(r(m, 16), r(m, 16), r(m, l)))
    return network.TLSympNetParams(K=r(m, l, n), b=r(m, l), mlp=mlp)


def _omega(n):
    eye = np.eye(n)
    return np.block([[np.zeros((n, n)), eye], [-eye, np.zeros((n, n))]])


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n,l", [(4, 4), (6, 3), (8, 11)])
def test_every_module_is_symplectic(seed, n, l):
    with jax.enable_x64(True):
        params = _random_params(seed, n, l=l)
        t = jnp.asarray([3.7])
        s = network.module_coefficients(params, t, 10.0, "swish")
        omega = _omega(n)
        z = jax.random.normal(jax.random.PRNGKey(seed + 10), (2 * n,), jnp.float64)
        for i in range(params.K.shape[0]):
            kind = network.module_kind(i)

            def f(zz, i=i, kind=kind):
                x, p = network.apply_module(params.K[i], params.b[i], s[i], kind,
                                            zz[None, :n], zz[None, n:])
                return jnp.concatenate([x[0], p[0]])

            J = np.asarray(jax.jit(jax.jacfwd(f))(z))
            np.testing.assert_allclose(J.T @ omega @ J, omega, atol=1e-10)

        def whole(zz):
            x, p = network.apply(params, zz[None, :n], zz[None, n:], t, 10.0)
            return jnp.concatenate([x[0], p[0]])

        J = np.asarray(jax.jit(jax.jacfwd(whole))(z))
        np.testing.assert_allclose(J.T @ omega @ J, omega, atol=1e-10)


@pytest.mark.parametrize("seed", [0, 3])
def test_inverse_round_trip(seed):
    with jax.enable_x64(True):
        n = 8
        params = _random_params(seed, n, scale=0.5)
        key = jax.random.PRNGKey(seed + 1)
        y, q = jax.random.normal(key, (2, 5, n), jnp.float64)
        t = jnp.linspace(0.0, 10.0, 5)
        fwd = jax.jit(lambda pr, a, b, s: network.apply(pr, a, b, s, 10.0, "tanh"))
        inv = jax.jit(lambda pr, a, b, s: network.apply_inverse(pr, a, b, s, 10.0, "tanh"))
        x, p = fwd(params, y, q, t)
        y2, q2 = inv(params, x, p, t)
        np.testing.assert_allclose(y2, y, atol=1e-10)
        np.testing.assert_allclose(q2, q, atol=1e-10)
        assert np.max(np.abs(np.asarray(x - y))) > 1e-2  # the map is not the identity


@pytest.mark.parametrize("seed", [0, 4, 5])
def test_boundary_preserved_for_random_parameters(seed):
    with jax.enable_x64(True):
        n = 6
        params = _random_params(seed, n, scale=2.0)
        y, q = jax.random.normal(jax.random.PRNGKey(seed), (2, 2, n), jnp.float64)
        t = jnp.asarray([0.0, 7.0])
        x, p = jax.jit(lambda *a: network.apply(*a, 7.0))(params, y, q, t)
        np.testing.assert_allclose(x, y, atol=1e-12)
        assert np.max(np.abs(np.asarray(p - q))) > 1e-2  # p is free to move at the ends


def test_published_sizes_and_init():
    # room swap M = 8: n = 32, l = 32, S = 100, 4 modules -> about 58k parameters
    params = network.init_tl_sympnet(jax.random.PRNGKey(0), 32, n_modules=4, hidden=100)
    assert 58_000 <= network.param_count(params) <= 59_000
    assert float(jnp.std(params.K)) == pytest.approx(0.01, rel=0.1)
    assert float(jnp.max(jnp.abs(params.b))) == 0.0
    # near identity at initialisation
    y, q = jax.random.normal(jax.random.PRNGKey(1), (2, 3, 32))
    x, p = jax.jit(lambda *a: network.apply(*a, 10.0))(params, y, q,
                                                        jnp.asarray([1.0, 5.0, 9.0]))
    assert float(jnp.max(jnp.abs(x - y))) < 1e-3


def test_unknown_activation_rejected():
    with pytest.raises(ValueError, match="activation"):
        network.activation_fn("relu6")


# Per-drone blocks (TSympOCNetConfig.drone_width): K of shape (m, M, w, blocks, dim).

def _blocked_params(seed, agents, w, blocks, dim, m=4, scale=1.0):
    rng = np.random.default_rng(seed)
    r = lambda *shape: jnp.asarray(scale * rng.standard_normal(shape))  # noqa: E731
    l = agents * w
    mlp = network.MLPParams(weights=(r(m, 1, 16), r(m, 16, 16), r(m, 16, l)),
                            biases=(r(m, 16), r(m, 16), r(m, l)))
    return network.TLSympNetParams(K=r(m, agents, w, blocks, dim), b=r(m, agents, w), mlp=mlp)


def _dense(params):
    """The same network with a full K (zeros outside the blocks), built entry by entry."""
    m, agents, w, blocks, dim = params.K.shape
    K = np.zeros((m, agents * w, agents * blocks * dim))
    for a in range(agents):
        for r in range(w):
            for b in range(blocks):
                for i in range(dim):
                    K[:, a * w + r, b * agents * dim + a * dim + i] = params.K[:, a, r, b, i]
    return params._replace(K=jnp.asarray(K), b=params.b.reshape(m, agents * w))


# 3-D (positions, velocities) and the 2-D first-order layout; the symplecticity test below
# takes the 2-D second-order one.
@pytest.mark.parametrize("agents,w,blocks,dim", [(2, 5, 2, 3), (4, 3, 1, 2)])
def test_blocked_network_is_the_full_network_with_zeros_outside_the_blocks(agents, w, blocks,
                                                                             dim):
    with jax.enable_x64(True):
        params = _blocked_params(7, agents, w, blocks, dim, scale=2.0)
        n = agents * blocks * dim
        assert network.is_blocked(params) and network.state_size(params) == n
        y, q = jax.random.normal(jax.random.PRNGKey(2), (2, 6, n), jnp.float64)
        t = jnp.linspace(0.3, 9.7, 6)
        x, p = network.apply(params, y, q, t, 10.0)
        xd, pd = network.apply(_dense(params), y, q, t, 10.0)
        np.testing.assert_allclose(x, xd, atol=1e-12)
        np.testing.assert_allclose(p, pd, atol=1e-12)
        assert np.max(np.abs(np.asarray(x - y))) > 1e-3  # not the identity
        y2, q2 = network.apply_inverse(params, x, p, t, 10.0)
        np.testing.assert_allclose(y2, y, atol=1e-10)
        np.testing.assert_allclose(q2, q, atol=1e-10)


def test_blocked_network_is_symplectic_and_drones_do_not_couple():
    with jax.enable_x64(True):
        agents, w, dim = 3, 4, 2
        params = _blocked_params(1, agents, w, 2, dim)
        n = agents * 2 * dim
        t = jnp.asarray([2.9])
        z = jax.random.normal(jax.random.PRNGKey(4), (2 * n,), jnp.float64)

        def whole(zz):
            x, p = network.apply(params, zz[None, :n], zz[None, n:], t, 10.0)
            return jnp.concatenate([x[0], p[0]])

        J = np.asarray(jax.jacfwd(whole)(z))
        omega = _omega(n)
        np.testing.assert_allclose(J.T @ omega @ J, omega, atol=1e-9)
        owner = np.tile(np.repeat(np.arange(agents), dim), 4)  # drone of each of z's entries
        assert np.all(J[owner[:, None] != owner[None, :]] == 0.0)
        assert np.abs(J[owner[:, None] == owner[None, :]]).max() > 1e-2


def test_blocked_init_shapes_and_layout_errors():
    params = network.init_tl_sympnet(jax.random.PRNGKey(0), 4 * 8, hidden=32, drone_width=3,
                                     layout=(8, 2))
    assert params.K.shape == (4, 8, 3, 2, 2) and params.b.shape == (4, 8, 3)
    assert params.mlp.weights[-1].shape == (4, 32, 24)
    assert float(jnp.std(params.K)) == pytest.approx(0.01, rel=0.2)
    with pytest.raises(ValueError, match="needs `layout`"):
        network.init_tl_sympnet(jax.random.PRNGKey(0), 32, drone_width=3)
    with pytest.raises(ValueError, match="dividing n = 30"):
        network.init_tl_sympnet(jax.random.PRNGKey(0), 30, drone_width=3, layout=(8, 2))


def test_blocked_params_round_trip_through_plain_arrays():
    from planners.tsympocnet.checkpoint import params_from_arrays, params_to_arrays

    params = _blocked_params(3, 5, 2, 2, 3)
    back = params_from_arrays(params_to_arrays(params))
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(back)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    arrays = params_to_arrays(params)
    arrays["params.b"] = arrays["params.b"][:, :4]
    with pytest.raises(ValueError, match="must have shape"):
        params_from_arrays(arrays)
