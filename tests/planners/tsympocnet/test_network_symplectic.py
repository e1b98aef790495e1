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
