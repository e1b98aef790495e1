"""The boundary-preserving TL-SympNet (paper section 3.2.2, ``ORIGINAL_CODE.md`` section 1).

Modules alternate, the first applied first (up, low, up, low, ...):

    up:   x <- x + K^T((K p + b) * s_up(t)),   s_up(t)  = 0.01 tau (1 - tau) MLP(tau),
    low:  p <- p + K^T((K x + b) * s_low(t)),  s_low(t) = 0.01 MLP(tau),

with tau = t / T, K (l x n), b (l) and a time MLP 1 -> S -> ... -> S -> l per module
(activation after every hidden layer, Glorot-normal weights, zero biases), and
K ~ 0.01 N(0, 1), b = 0, so the initial map is close to the identity. Every module
is affine in z = (x, p) for fixed t with a symmetric shear K^T diag(s) K, hence
symplectic; the up modules vanish at t = 0 and t = T, so x(0), x(T) equal the
latent's. The paper's factor t(T - t) is the code's tau(1 - tau) (T^2 absorbed in
the MLP), and the 0.01 scales are the code's.

Parameters are a :class:`TLSympNetParams` pytree with every module stacked on a
leading axis, so all time MLPs run as one batched product.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from tsymp_env.checks import check_choice

__all__ = ["MLPParams", "TLSympNetParams", "activation_fn", "apply", "apply_inverse",
           "init_mlp", "init_tl_sympnet", "mlp", "module_coefficients", "module_kind",
           "param_count", "apply_module"]

_SCALE = 0.01


class MLPParams(NamedTuple):
    """Weights and biases of a stack of MLPs (leading axis = stack), layer by layer."""

    weights: tuple[jax.Array, ...]
    biases: tuple[jax.Array, ...]


class TLSympNetParams(NamedTuple):
    """Parameters of a TL-SympNet with `m` modules.

    Attributes:
        K: Shape (m, l, n).
        b: Shape (m, l).
        mlp: The m time MLPs, stacked.
    """

    K: jax.Array
    b: jax.Array
    mlp: MLPParams


def activation_fn(name: str) -> Callable[[jax.Array], jax.Array]:
    """The activation function called `name` (see the config)."""
    table = {"swish": jax.nn.swish, "tanh": jnp.tanh, "sigmoid": jax.nn.sigmoid,
             "gelu": jax.nn.gelu, "softplus": jax.nn.softplus}
    check_choice("activation", name, sorted(table))
    return table[name]


def init_mlp(key: jax.Array, sizes: tuple[int, ...], stack: int,
             dtype: jnp.dtype | str = jnp.float32) -> MLPParams:
    """`stack` MLPs with layer sizes `sizes`: Glorot-normal weights, zero biases."""
    init = jax.nn.initializers.glorot_normal()
    keys = jax.random.split(key, len(sizes) - 1)
    weights = tuple(jax.vmap(lambda k, a=a, b=b: init(k, (a, b), dtype))(
        jax.random.split(keys[i], stack)) for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])))
    biases = tuple(jnp.zeros((stack, b), dtype) for b in sizes[1:])
    return MLPParams(weights, biases)


def mlp(params: MLPParams, inputs: jax.Array, activation: str) -> jax.Array:
    """Applies the stacked MLPs to shared inputs.

    Args:
        params: m stacked MLPs.
        inputs: Shape (N, in).
        activation: Activation name, applied after every hidden layer.

    Returns:
        Shape (m, N, out).
    """
    act = activation_fn(activation)
    h = jnp.einsum("ni,mio->mno", inputs, params.weights[0]) + params.biases[0][:, None]
    for w, b in zip(params.weights[1:], params.biases[1:]):
        h = jnp.einsum("mni,mio->mno", act(h), w) + b[:, None]
    return h


def init_tl_sympnet(key: jax.Array, n: int, *, n_modules: int = 4, width: int | None = None,
                    hidden: int = 100, hidden_layers: int = 2,
                    dtype: jnp.dtype | str = jnp.float32) -> TLSympNetParams:
    """Published initialisation: K ~ 0.01 N(0, 1), b = 0, Glorot-normal time MLPs.

    Args:
        key: PRNG key.
        n: State dimension (x and p each have n entries).
        n_modules: Number of modules m.
        width: Rows l of K (default n).
        hidden: Hidden width S of the time MLPs.
        hidden_layers: Hidden layers of the time MLPs.
        dtype: Parameter dtype.
    """
    l = n if width is None else width
    k_key, m_key = jax.random.split(key)
    K = _SCALE * jax.random.normal(k_key, (n_modules, l, n), dtype)
    sizes = (1,) + (hidden,) * hidden_layers + (l,)
    return TLSympNetParams(K=K, b=jnp.zeros((n_modules, l), dtype),
                           mlp=init_mlp(m_key, sizes, n_modules, dtype))


def module_kind(i: int) -> str:
    """"up" for even module indices (applied first), "low" for odd."""
    return "up" if i % 2 == 0 else "low"


def module_coefficients(params: TLSympNetParams, t: jax.Array, horizon: float,
                        activation: str) -> jax.Array:
    """s_i(t) of every module, shape (m, N, l), for times `t` of shape (N,)."""
    tau = (t / horizon)[:, None]
    raw = _SCALE * mlp(params.mlp, tau, activation)
    m = params.K.shape[0]
    up = jnp.array([module_kind(i) == "up" for i in range(m)])[:, None, None]
    return jnp.where(up, tau * (1.0 - tau) * raw, raw)


def apply_module(K: jax.Array, b: jax.Array, s: jax.Array, kind: str, x: jax.Array,
                 p: jax.Array, sign: float = 1.0) -> tuple[jax.Array, jax.Array]:
    """One module (or its inverse with sign = -1) on a batch: x, p (N, n), s (N, l)."""
    if kind == "up":
        return x + sign * ((p @ K.T + b) * s) @ K, p
    return x, p + sign * ((x @ K.T + b) * s) @ K


def apply(params: TLSympNetParams, y: jax.Array, q: jax.Array, t: jax.Array, horizon: float,
          activation: str = "swish") -> tuple[jax.Array, jax.Array]:
    """(x, p) = phi_t(y, q): the network applied to latent points.

    Args:
        params: Network parameters.
        y: Latent states, shape (N, n).
        q: Latent costates, shape (N, n).
        t: Times, shape (N,).
        horizon: T.
        activation: Time-MLP activation.

    Returns:
        x and p, each shape (N, n).
    """
    s = module_coefficients(params, t, horizon, activation)
    x, p = y, q
    for i in range(params.K.shape[0]):
        x, p = apply_module(params.K[i], params.b[i], s[i], module_kind(i), x, p)
    return x, p


def apply_inverse(params: TLSympNetParams, x: jax.Array, p: jax.Array, t: jax.Array,
                  horizon: float, activation: str = "swish") -> tuple[jax.Array, jax.Array]:
    """(y, q) = phi_t^-1(x, p): the modules undone in reverse order."""
    s = module_coefficients(params, t, horizon, activation)
    y, q = x, p
    for i in reversed(range(params.K.shape[0])):
        y, q = apply_module(params.K[i], params.b[i], s[i], module_kind(i), y, q, sign=-1.0)
    return y, q


def param_count(params: TLSympNetParams | object) -> int:
    """Number of scalar parameters of any pytree."""
    return int(sum(leaf.size for leaf in jax.tree_util.tree_leaves(params)))
