"""The optimal control problem of a scenario: constraints, penalty, Hamiltonian.

Problem (per ``ORIGINAL_CODE.md`` section 3; state layout of
:mod:`tsymp_env.dynamics`, x = (positions, velocities) flattened agent-major):

    minimise  int_0^T sum_i 1/2|u_i|^2 + 1/2 c|v_i|^2 dt
    s.t.      w' = v,  v' = u - k v*|v|   (componentwise |v|),
              x(0) = x0, x(T) = xT,  h(x(t)) >= 0,

with h the clearances of :mod:`tsymp_env.geometry` (walls, obstacles, pairs): the
environment's collision checks, not a copy. The constraint enters through the
published penalty (the code's version, which the published table used):

    beta_l(h) = -log h                                  for h > l,
              = -log l + 1/2(((h - 2 l)/l)^2 - 1)       for h <= l   (C^1 at h = l),
    U(h)      = max(0, max_i beta_l(h_i))               (max over all entries, floored),
    H(x, p)   = p.f(x) + 1/2|B^T p|^2 - 1/2 c|v|^2 - eps U(h(x)),

and the optimal control is u = B^T p (the velocity block of p). The paper's second
branch of beta_l has a typo (it keeps -log h); the code's C^1 branch is used here.

``penalty_kind="sum"`` (not the paper's; a lever for many drones, issue #4) replaces the
max by a sum over constraint entries of a barrier cut off at h = a (``cutoff``):

    psi(h) = beta_l(h) + log a + h/a - 1   for h < a,   0 for h >= a,
    U(h)   = sum_i psi(h_i),

psi is beta_l minus its tangent at a, so it is C^1 (psi(a) = psi'(a) = 0) and every
pair closer than a is pushed apart, not only the closest one: with the max, one
gradient reaches a single pair per time sample however many pairs are in contact.

With ``first_order=True`` the problem is the warm-up one of the published 3-D code:
w' = u, x = positions only, H = 1/2|p|^2 - eps U(h(w)).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from tsymp_env.checks import check_choice, check_float
from tsymp_env.geometry import Geometry, obstacle_clearances, pair_clearances, wall_clearances
from tsymp_env.scenario import Scenario

__all__ = ["PENALTIES", "ControlProblem", "cutoff_barrier_penalty", "log_barrier_penalty"]

PENALTIES = ("max", "sum")


def _beta(h: jax.Array, l: jax.Array | float) -> jax.Array:
    """beta_l(h) elementwise (see module docstring)."""
    safe = jnp.where(h > l, h, l)  # keeps log finite and its gradient NaN-free
    return jnp.where(h > l, -jnp.log(safe), -jnp.log(l) + 0.5 * (((h - 2.0 * l) / l) ** 2 - 1.0))


def log_barrier_penalty(h: jax.Array, l: jax.Array | float) -> jax.Array:
    """U(h) = max(0, max_i beta_l(h_i)) of the published code (see module docstring).

    Args:
        h: Constraint values, any shape (flattened).
        l: Width l > 0 of the quadratic branch.
    """
    h = jnp.ravel(h)
    if h.size == 0:
        return jnp.zeros((), dtype=h.dtype)
    return jnp.maximum(0.0, jnp.max(_beta(h, l)))


def cutoff_barrier_penalty(h: jax.Array, l: jax.Array | float, cutoff: float) -> jax.Array:
    """U(h) = sum_i psi(h_i), the C^1 barrier cut off at `cutoff` (see module docstring).

    Args:
        h: Constraint values, any shape (flattened).
        l: Width l > 0 of the quadratic branch (below `cutoff`).
        cutoff: Clearance a > l from which a constraint contributes nothing.
    """
    h = jnp.ravel(h)
    near = h < cutoff
    psi = _beta(h, l) + jnp.log(cutoff) + h / cutoff - 1.0
    return jnp.sum(jnp.where(near, psi, 0.0))


@dataclass(frozen=True, kw_only=True, eq=False)
class ControlProblem:
    """Static description of the path-planning optimal control problem.

    Build it with :meth:`from_scenario`. Methods are pure functions of arrays (the
    geometry is a constant inside them), usable under ``jax.jit``/``jax.vmap``.

    Args:
        n_agents: Number of drones M.
        dim: Spatial dimension.
        horizon: Final time T.
        drag: Drag coefficient k.
        velocity_cost: Weight c.
        radius: Drone radius used in the constraints (C_d plus any safety margin).
        geometry: Obstacles and walls.
        x0: Initial state, shape (n,).
        xT: Final state, shape (n,).
        first_order: The warm-up problem w' = u (x = positions only).
        penalty_kind: "max" (published) or "sum" (cut-off barrier summed over constraints).
        cutoff: Clearance a from which the "sum" penalty vanishes (> the stage's l).
    """

    n_agents: int
    dim: int
    horizon: float
    drag: float
    velocity_cost: float
    radius: float
    geometry: Geometry
    x0: np.ndarray
    xT: np.ndarray
    first_order: bool = False
    penalty_kind: str = "max"
    cutoff: float = 0.1

    def __post_init__(self) -> None:
        check_choice("penalty_kind", self.penalty_kind, PENALTIES)
        check_float("cutoff", self.cutoff, minimum=0, exclusive=True)
        n = self.state_dim
        for key in ("x0", "xT"):
            value = np.asarray(getattr(self, key), dtype=np.float64)
            if value.shape != (n,):
                raise ValueError(f"`{key}` must have shape ({n},), got {value.shape}")
            object.__setattr__(self, key, value)

    @classmethod
    def from_scenario(cls, scenario: Scenario, *, margin: float = 0.0,
                      first_order: bool = False, penalty_kind: str = "max",
                      cutoff: float = 0.1) -> ControlProblem:
        """The problem of `scenario`, with the drone radius inflated by `margin` >= 0."""
        if not margin >= 0:
            raise ValueError(f"`margin` must be >= 0, got {margin!r}")
        if first_order:
            x0, xT = scenario.starts.ravel(), scenario.goals.ravel()
        else:
            x0 = np.concatenate([scenario.starts.ravel(), scenario.start_velocities.ravel()])
            xT = np.concatenate([scenario.goals.ravel(), scenario.goal_velocities.ravel()])
        return cls(n_agents=scenario.n_agents, dim=scenario.dim, horizon=scenario.horizon,
                   drag=scenario.drag, velocity_cost=scenario.velocity_cost,
                   radius=scenario.radius + margin, geometry=scenario.geometry(),
                   x0=x0, xT=xT, first_order=first_order, penalty_kind=penalty_kind,
                   cutoff=cutoff)

    def with_boundary(self, x0: Any, xT: Any) -> ControlProblem:
        """A copy with other boundary states (the warm-up continuation moves them)."""
        return ControlProblem(**{**self.__dict__, "x0": x0, "xT": xT})

    @property
    def state_dim(self) -> int:
        """n = 2 M dim (M dim for the first-order problem)."""
        return self.n_agents * self.dim * (1 if self.first_order else 2)

    def positions(self, x: jax.Array) -> jax.Array:
        """Positions of a state, shape (..., n_agents, dim)."""
        m, d = self.n_agents, self.dim
        return x[..., : m * d].reshape(*x.shape[:-1], m, d)

    def velocities(self, x: jax.Array) -> jax.Array:
        """Velocities of a (second-order) state, shape (..., n_agents, dim)."""
        m, d = self.n_agents, self.dim
        return x[..., m * d:].reshape(*x.shape[:-1], m, d)

    def control(self, p: jax.Array) -> jax.Array:
        """Optimal control u = B^T p, shape (..., n_agents, dim)."""
        if self.first_order:
            return p.reshape(*p.shape[:-1], self.n_agents, self.dim)
        return self.velocities(p)

    def constraints(self, x: jax.Array) -> jax.Array:
        """h(x): walls, obstacles and pairs of one state, flat."""
        w = self.positions(x)
        parts = [wall_clearances(w, self.geometry.room, self.radius).ravel(),
                 obstacle_clearances(w, self.geometry, self.radius).ravel(),
                 pair_clearances(w, self.radius)]
        return jnp.concatenate(parts)

    def penalty(self, x: jax.Array, eps: jax.Array | float, l: jax.Array | float) -> jax.Array:
        """eps * U_l(h(x)) of one state."""
        if self.penalty_kind == "sum":
            return eps * cutoff_barrier_penalty(self.constraints(x), l, self.cutoff)
        return eps * log_barrier_penalty(self.constraints(x), l)

    def dynamics(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """x' = f(x) + B u for one state, u of shape (n_agents, dim)."""
        if self.first_order:
            return u.ravel()
        v = self.velocities(x)
        a = u - self.drag * v * jnp.abs(v)
        return jnp.concatenate([v.ravel(), a.ravel()])

    def kinetic_hamiltonian(self, x: jax.Array, p: jax.Array) -> jax.Array:
        """H without its penalty term: p.f(x) + 1/2|B^T p|^2 - 1/2 c|v|^2 (1/2|p|^2 first-order)."""
        if self.first_order:
            return 0.5 * jnp.sum(p * p)
        u = self.control(p)
        v = self.velocities(x)
        drift = jnp.concatenate([v.ravel(), (-self.drag * v * jnp.abs(v)).ravel()])
        return jnp.dot(p, drift) + 0.5 * jnp.sum(u * u) - 0.5 * self.velocity_cost * jnp.sum(v * v)

    def hamiltonian(self, x: jax.Array, p: jax.Array, eps: jax.Array | float,
                    l: jax.Array | float) -> jax.Array:
        """H_{eps,l}(x, p) of one phase-space point (x, p), each shape (n,)."""
        return self.kinetic_hamiltonian(x, p) - self.penalty(x, eps, l)

    def hamiltonian_vector_field(self, x: jax.Array, p: jax.Array, eps: jax.Array | float,
                                 l: jax.Array | float) -> tuple[jax.Array, jax.Array]:
        """(x', p') = (dH/dp, -dH/dx) of one phase-space point."""
        dx, dp = jax.grad(self.hamiltonian, argnums=(0, 1))(x, p, eps, l)
        return dp, -dx
