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

Per-drone blocks (``TSympOCNetConfig.drone_width``, not published): K may instead be
block-diagonal by drone, w rows for each drone acting on that drone's own positions and
velocities only, stored as shape (m, M, w, blocks, dim) against the state's layout
(blocks = 2 for (positions, velocities), 1 for the first-order warm-up). The module is
the same shear K^T diag(s) K with a K that has zeros outside the blocks, so it is
symplectic and boundary-preserving alike; a module costs O(M w) per time instead of
O(l n) = O(M^2), and the time MLPs end with M w outputs (w coefficients per drone).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from tsymp_env.checks import check_choice

__all__ = ["MLPParams", "TLSympNetParams", "activation_fn", "apply", "apply_inverse",
           "apply_module", "init_mlp", "init_tl_sympnet", "is_blocked", "mlp",
           "module_coefficients", "module_kind", "param_count", "state_size"]

_SCALE = 0.01


class MLPParams(NamedTuple):
    """Weights and biases of a stack of MLPs (leading axis = stack), layer by layer."""

    weights: tuple[jax.Array, ...]
    biases: tuple[jax.Array, ...]


class TLSympNetParams(NamedTuple):
    """Parameters of a TL-SympNet with `m` modules.

    Attributes:
        K: Shape (m, l, n); with per-drone blocks (m, M, w, blocks, dim), l = M w.
        b: Shape (m, l); with per-drone blocks (m, M, w).
        mlp: The m time MLPs, stacked (l outputs each).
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
                    dtype: jnp.dtype | str = jnp.float32, drone_width: int | None = None,
                    layout: tuple[int, int] | None = None) -> TLSympNetParams:
    """Published initialisation: K ~ 0.01 N(0, 1), b = 0, Glorot-normal time MLPs.

    Args:
        key: PRNG key.
        n: State dimension (x and p each have n entries).
        n_modules: Number of modules m.
        width: Rows l of K (default n); not used with `drone_width`.
        hidden: Hidden width S of the time MLPs.
        hidden_layers: Hidden layers of the time MLPs.
        dtype: Parameter dtype.
        drone_width: None (published: K couples every entry) or w: per-drone blocks of
            w rows (see the module docstring).
        layout: (n_agents, dim), needed with `drone_width`: n must be a multiple of
            n_agents dim (blocks = n / (n_agents dim) of (..., n_agents, dim) entries).

    Raises:
        ValueError: If `drone_width` is given without a `layout` that divides n.
    """
    k_key, m_key = jax.random.split(key)
    if drone_width is None:
        l = n if width is None else width
        K = _SCALE * jax.random.normal(k_key, (n_modules, l, n), dtype)
        b = jnp.zeros((n_modules, l), dtype)
    else:
        if layout is None or n % (layout[0] * layout[1]):
            raise ValueError(f"`drone_width` needs `layout` = (n_agents, dim) dividing n = {n}, "
                             f"got {layout!r}")
        agents, dim = layout
        l = agents * drone_width
        K = _SCALE * jax.random.normal(
            k_key, (n_modules, agents, drone_width, n // (agents * dim), dim), dtype)
        b = jnp.zeros((n_modules, agents, drone_width), dtype)
    sizes = (1,) + (hidden,) * hidden_layers + (l,)
    return TLSympNetParams(K=K, b=b, mlp=init_mlp(m_key, sizes, n_modules, dtype))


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


def is_blocked(params: TLSympNetParams) -> bool:
    """Whether K has per-drone blocks (shape (m, M, w, blocks, dim))."""
    return params.K.ndim == 5


def state_size(params: TLSympNetParams) -> int:
    """n, the number of entries of x (and of p) the network acts on."""
    if is_blocked(params):
        agents, _, blocks, dim = params.K.shape[1:]
        return agents * blocks * dim
    return params.K.shape[-1]


def _shear(K: jax.Array, b: jax.Array, s: jax.Array, v: jax.Array) -> jax.Array:
    """K^T((K v + b) * s) for a batch v (..., n); K (l, n) or blocks (M, w, blocks, dim)."""
    if K.ndim == 2:
        return ((v @ K.T + b) * s) @ K
    agents, w, blocks, dim = K.shape
    lead = v.shape[:-1]
    h = jnp.einsum("...bai,awbi->...aw", v.reshape(*lead, blocks, agents, dim), K) + b
    h = h * s.reshape(*lead, agents, w)
    return jnp.einsum("...aw,awbi->...bai", h, K).reshape(v.shape)


def apply_module(K: jax.Array, b: jax.Array, s: jax.Array, kind: str, x: jax.Array,
                 p: jax.Array, sign: float = 1.0) -> tuple[jax.Array, jax.Array]:
    """One module (or its inverse with sign = -1) on a batch: x, p (N, n), s (N, l)."""
    if kind == "up":
        return x + sign * _shear(K, b, s, p), p
    return x, p + sign * _shear(K, b, s, x)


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
