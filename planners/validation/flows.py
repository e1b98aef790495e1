"""The Hamiltonian flow of the shooting validator and its variational equations.

Integrated by scipy's ``solve_ivp`` or JAX's Dopri5 (``jax.experimental.ode``).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental.ode import odeint
from scipy.integrate import solve_ivp

from planners.problem import ControlProblem

_ESCAPE = 1e3  # |w| beyond this counts as a blown-up trajectory
_MXSTEP = 200_000  # JAX Dopri5 steps per output interval at most


def _fields(problem: ControlProblem) -> tuple[Any, Any]:
    """The float64 vector field of (x, p) and its variational extension (z, S), pure."""
    n = problem.state_dim

    def field(z: jax.Array, eps: jax.Array, l: jax.Array) -> jax.Array:
        dx, dp = problem.hamiltonian_vector_field(z[:n], z[n:], eps, l)
        return jnp.concatenate([dx, dp])

    def augmented(y: jax.Array, eps: jax.Array, l: jax.Array) -> jax.Array:
        z, sens = y[:2 * n], y[2 * n:].reshape(2 * n, 2 * n)
        dz, tangent = jax.linearize(lambda q: field(q, eps, l), z)
        dsens = jax.vmap(tangent, in_axes=1, out_axes=1)(sens)
        return jnp.concatenate([dz, dsens.ravel()])

    return field, augmented


@functools.lru_cache(maxsize=16)
def _scipy_fields(problem: ControlProblem) -> tuple[Any, Any]:
    field, augmented = _fields(problem)
    return jax.jit(field), jax.jit(augmented)


@functools.lru_cache(maxsize=16)
def _jax_flows(problem: ControlProblem, rtol: float, atol: float) -> tuple[Any, Any]:
    """Jitted, segment-vmapped Dopri5 flows: ends with sensitivities, and dense output."""
    n = problem.state_dim
    field, augmented = _fields(problem)

    def guarded(fun: Any) -> Any:
        # Freezes a blown-up trajectory so that the adaptive step does not collapse.
        def rhs(y: jax.Array, _t: jax.Array, eps: jax.Array, l: jax.Array) -> jax.Array:
            return jnp.where(jnp.max(jnp.abs(y[:n])) > _ESCAPE, 0.0, fun(y, eps, l))
        return rhs

    def run(fun: Any, y0: jax.Array, ts: jax.Array, eps: jax.Array, l: jax.Array) -> jax.Array:
        return odeint(guarded(fun), y0, ts, eps, l, rtol=rtol, atol=atol, mxstep=_MXSTEP)

    ends_aug = jax.jit(jax.vmap(lambda y0, span, eps, l: run(augmented, y0, span, eps, l)[-1],
                                in_axes=(0, 0, None, None)))
    dense = jax.jit(jax.vmap(lambda y0, ts, eps, l: run(field, y0, ts, eps, l),
                             in_axes=(0, 0, None, None)))
    return ends_aug, dense


def _integrate(fun: Any, y0: np.ndarray, span: tuple[float, float], eps: float, l: float,
               method: str, rtol: float, atol: float, n_state: int,
               t_eval: np.ndarray | None = None) -> Any:
    """One ``solve_ivp`` run; stops early (status 1) once a position leaves |w| < 1e3."""
    eps_a, l_a = jnp.float64(eps), jnp.float64(l)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return np.asarray(fun(jnp.asarray(y), eps_a, l_a))

    def escaped(_t: float, y: np.ndarray) -> float:
        return _ESCAPE - float(np.max(np.abs(y[:n_state])))

    escaped.terminal = True  # type: ignore[attr-defined]
    return solve_ivp(rhs, span, y0, method=method, rtol=rtol, atol=atol, t_eval=t_eval,
                     events=escaped)


class _Flow:
    """Segment ends (optionally with sensitivities) and dense output, by either backend."""

    def __init__(self, problem: ControlProblem, nodes: np.ndarray, t_out: np.ndarray, eps: float,
                 l: float, method: str, rtol: float, atol: float) -> None:
        self.problem, self.nodes, self.method = problem, nodes, method
        self.eps, self.l, self.rtol, self.atol = eps, l, rtol, atol
        self.n = problem.state_dim
        self.spans = np.stack([nodes[:-1], nodes[1:]], axis=-1)
        self.t_out = t_out
        # Each segment evaluates the whole output grid clipped to its span, between its own
        # start and end: one shape, so one compilation serves residuals and output alike.
        self._ts = np.concatenate([self.spans[:, :1],
                                   np.clip(t_out[None, :], self.spans[:, :1], self.spans[:, 1:]),
                                   self.spans[:, 1:]], axis=1)
        if method == "jax_dopri5":
            self._ends_aug, self._dense = _jax_flows(problem, rtol, atol)
        else:
            self._field, self._aug = _scipy_fields(problem)

    def _ok(self, ends: np.ndarray) -> bool:
        return bool(np.all(np.isfinite(ends))
                    and np.max(np.abs(ends[:, :self.n])) < _ESCAPE)

    def ends(self, starts: np.ndarray, jacobian: bool) -> np.ndarray | None:
        """States at the segment ends from `starts` (N, 2 n), (N, 2 n + 4 n^2) with S."""
        n = self.n
        y0 = starts
        if jacobian:
            eye = np.broadcast_to(np.eye(2 * n).ravel(), (len(starts), 4 * n * n))
            y0 = np.concatenate([starts, eye], axis=-1)
        if self.method == "jax_dopri5":
            args = (jnp.float64(self.eps), jnp.float64(self.l))
            if jacobian:
                out = np.asarray(self._ends_aug(jnp.asarray(y0), jnp.asarray(self.spans), *args))
            else:
                out = np.asarray(self._dense(jnp.asarray(y0), jnp.asarray(self._ts), *args))
                self._last = (starts, out)
                out = out[:, -1]
        else:
            fun = self._aug if jacobian else self._field
            rows = []
            for y, span in zip(y0, self.spans):
                sol = _integrate(fun, y, tuple(span), self.eps, self.l, self.method, self.rtol,
                                 self.atol, n)
                if sol.status != 0:
                    return None
                rows.append(sol.y[:, -1])
            out = np.stack(rows)
        return out if self._ok(out) else None

    def dense(self, starts: np.ndarray) -> np.ndarray:
        """(x, p) on the output grid (K,), each time from the segment that contains it."""
        t_out, n_seg = self.t_out, len(starts)
        seg = np.clip(np.searchsorted(self.nodes, t_out, side="right") - 1, 0, n_seg - 1)
        states = np.full((t_out.size, 2 * self.n), np.nan)
        if self.method == "jax_dopri5":
            last = getattr(self, "_last", None)
            if last is not None and np.array_equal(last[0], starts):
                out = last[1]
            else:
                out = np.asarray(self._dense(jnp.asarray(starts), jnp.asarray(self._ts),
                                             jnp.float64(self.eps), jnp.float64(self.l)))
            states = out[seg, 1 + np.arange(t_out.size)]
            at_node = t_out == self.nodes[seg]
            states[at_node] = starts[seg[at_node]]  # 0/0 interpolation where no step was taken
        else:
            for j in range(n_seg):
                mask = seg == j
                if mask.any():
                    sol = _integrate(self._field, starts[j], tuple(self.spans[j]), self.eps,
                                     self.l, self.method, self.rtol, self.atol, self.n,
                                     t_eval=t_out[mask])
                    if sol.status == 0:
                        states[mask] = sol.y.T
        return states
