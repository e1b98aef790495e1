"""One compiled TSympOCNet re-plan, reused across re-plans of every remaining horizon.

A re-plan from step k solves the scenario "from the current state to the (current)
goals in the remaining time T_r = T - t_k" with a few Adam steps, warm-started from
the previous network parameters. Everything that changes from one re-plan to the
next is traced data of one jitted program (:class:`ReplanInputs`): the latent LQR
solution of the new boundary (same grid size for every T_r), T_r itself, the elapsed
time t_k, the penalty (eps, l), the obstacles (padded to a fixed capacity with
obstacles far outside the room, which no penalty sees) and the PRNG key. The shapes
depend only on the number of drones, so the program compiles once per drone count
(:attr:`ReplanProgram.n_traces` counts the traces).

The network is the plan's TL-SympNet on the window [t_k, T] of the original clock:
its time MLPs read tau = (t_k + s) / T at the window time s in [0, T_r], and the "up"
modules vanish to second order at both ends of the window (factor (sigma (1 - sigma))^2,
sigma = s / T_r, where the first plan's network has sigma (1 - sigma)), so the plan
starts and ends exactly at the latent's boundary states and with the latent's rates:
a re-plan leaves the current state with the drones' current velocity. With the first
order factor the path left the start along another tangent than the drones' velocity
(about 0.1 m/s off after 100 Adam steps on room_swap M = 8), a kink that the tracker
could not follow where the new plan took over (1 to 8 cm off the checked path, into a
pop-up obstacle). The first plan's parameters are the warm start of the first re-plan
(the same modules and clock, a slightly different map), and each re-plan's parameters
the warm start of the next.
"""

from __future__ import annotations

from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
import scipy.linalg

from planners.problem import ControlProblem
from planners.tsympocnet import network
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.latent import (
    LatentTrajectory,
    agent_lqr,
    hamiltonian_matrix,
    interpolate_latent,
)
from planners.tsympocnet.loss import boundary_error, hamiltonian_residuals, sample_times
from tsymp_env.checks import check_float, check_int
from tsymp_env.geometry import Geometry
from tsymp_env.scenario import Scenario

__all__ = ["ObstacleCapacity", "ProgramSpec", "ReplanInputs", "ReplanOutput", "ReplanProgram",
           "bucket_capacity", "latent_by_steps", "pad_geometry", "window_trajectory"]

_FAR = 1.0e3  # padding obstacles sit this far outside the room: clearance ~1e3, no penalty


class ObstacleCapacity(NamedTuple):
    """How many obstacles of each kind the compiled program holds (padded up to these)."""

    circles: int
    segments: int
    boxes: int


class ReplanInputs(NamedTuple):
    """Traced inputs of one re-plan (same shapes for every re-plan of one drone count).

    Attributes:
        latent: The latent LQR solution of the re-plan's boundary on [0, T_r].
        horizon: The remaining time T_r.
        elapsed: The time t_k already flown (the network's clock starts there).
        eps: Penalty weight.
        l: Penalty width.
        geometry: Obstacles padded to the program's capacity, and the walls.
        key: PRNG key of the time samples.
        steps: The Adam steps this re-plan runs (int32, 1 to the program's ``steps``): a
            traced loop bound, so every budget up to the program's shares its compilation.
    """

    latent: LatentTrajectory
    horizon: jax.Array
    elapsed: jax.Array
    eps: jax.Array
    l: jax.Array
    geometry: Geometry
    key: jax.Array
    steps: jax.Array


class ReplanOutput(NamedTuple):
    """What one compiled re-plan returns.

    Attributes:
        params: The network parameters after the Adam steps.
        loss: The loss on the uniform output times at the end.
        h_min: The least (inflated-radius) constraint value on those times.
        x: States on the output times, shape (n_out, n).
        p: Costates on the output times, shape (n_out, n).
    """

    params: Any
    loss: jax.Array
    h_min: jax.Array
    x: jax.Array
    p: jax.Array


def window_trajectory(params: network.TLSympNetParams, latent: LatentTrajectory, s: jax.Array,
                      horizon: jax.Array, elapsed: jax.Array, full_horizon: float,
                      activation: str) -> tuple[jax.Array, ...]:
    """(x, p, x', p') at window times `s` in [0, T_r], through one JVP over (y, q, s).

    Args:
        params: TL-SympNet parameters (trained on the clock [0, `full_horizon`]).
        latent: The latent solution on [0, T_r].
        s: Window times, shape (N,).
        horizon: T_r.
        elapsed: t_k, the start of the window on the network's clock.
        full_horizon: T, the length of the network's clock.
        activation: Time-MLP activation.
    """
    z, zdot = interpolate_latent(latent, s, horizon)
    n = z.shape[-1] // 2

    def phi(y: jax.Array, q: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
        sigma = (t / horizon)[:, None]
        raw = 0.01 * network.mlp(params.mlp, (elapsed + t)[:, None] / full_horizon, activation)
        x, p = y, q
        for i in range(params.K.shape[0]):
            kind = network.module_kind(i)
            coeff = (sigma * (1.0 - sigma))**2 * raw[i] if kind == "up" else raw[i]
            x, p = network.apply_module(params.K[i], params.b[i], coeff, kind, x, p)
        return x, p

    (x, p), (xdot, pdot) = jax.jvp(phi, (z[:, :n], z[:, n:], s),
                                   (zdot[:, :n], zdot[:, n:], jnp.ones_like(s)))
    return x, p, xdot, pdot


def latent_by_steps(problem: ControlProblem, n_grid: int,
                    dtype: jnp.dtype | str = jnp.float32) -> LatentTrajectory:
    """:func:`planners.tsympocnet.latent.solve_latent`, with the grid propagated step by step.

    The same latent LQR solution z(t) = expm(Hm t) z0 on `n_grid` uniform points of
    [0, T], computed in float64 as z_{g+1} = expm(Hm h) z_g with one 4 d x 4 d
    exponential per call (the batch of `n_grid` exponentials of ``solve_latent`` took
    most of a re-plan's time). Second-order problems only.
    """
    m, d, T = problem.n_agents, problem.dim, problem.horizon
    Hm = hamiltonian_matrix(*agent_lqr(d, problem.velocity_cost))
    dx = 2 * d
    rows = lambda x: x.reshape(2, m, d).transpose(1, 0, 2).reshape(m, dx)  # noqa: E731
    x0, xT = rows(np.asarray(problem.x0, np.float64)), rows(np.asarray(problem.xT, np.float64))
    phi = scipy.linalg.expm(Hm * T)
    q0 = np.linalg.solve(phi[:dx, dx:], (xT - x0 @ phi[:dx, :dx].T).T).T
    # Blocks of b steps: powers E^0..E^(b-1) of the one-step map, then one start per block.
    step = scipy.linalg.expm(Hm * (T / (n_grid - 1))).T
    b = int(np.ceil(np.sqrt(n_grid)))
    powers = np.empty((b, 2 * dx, 2 * dx))
    powers[0] = np.eye(2 * dx)
    for r in range(1, b):
        powers[r] = powers[r - 1] @ step
    jump = powers[-1] @ step
    starts = np.empty((b, m, 2 * dx))
    starts[0] = np.concatenate([x0, q0], axis=-1)
    for k in range(1, b):
        starts[k] = starts[k - 1] @ jump
    z = np.einsum("kmi,rij->krmj", starts, powers).reshape(b * b, m, 2 * dx)[:n_grid]
    zdot = z @ Hm.T

    def glob(a: np.ndarray) -> np.ndarray:  # (G, M, 2 d) per agent -> (G, 2 M d) global
        return np.moveaxis(a.reshape(n_grid, m, 2, d), 1, 2).reshape(n_grid, dx * m)

    z_g = np.concatenate([glob(z[..., :dx]), glob(z[..., dx:])], axis=-1)
    zd_g = np.concatenate([glob(zdot[..., :dx]), glob(zdot[..., dx:])], axis=-1)
    z_g[0, : problem.state_dim] = problem.x0
    z_g[-1, : problem.state_dim] = problem.xT
    cast = lambda a: jnp.asarray(a, dtype=dtype)  # noqa: E731
    return LatentTrajectory(z=cast(z_g), zdot=cast(zd_g), x0=cast(problem.x0),
                            xT=cast(problem.xT))


def _pad(rows: np.ndarray, count: int, fill: np.ndarray) -> np.ndarray:
    extra = count - rows.shape[0]
    return rows if extra <= 0 else np.concatenate([rows, np.broadcast_to(fill, (extra,
                                                                                *fill.shape))])


def bucket_capacity(geometry: Geometry) -> ObstacleCapacity:
    """A capacity for `geometry` from a few sizes: of each kind of obstacle the next power
    of two of its count (circles at least 4, room for pop-up obstacles and failed drones),
    so that a checked geometry that gains an obstacle rarely needs a new compilation."""
    def bucket(n: int, minimum: int) -> int:
        return max(minimum, 1 << max(0, n - 1).bit_length()) if n or minimum else 0

    g = geometry
    return ObstacleCapacity(bucket(g.circle_radii.shape[0], 4),
                            bucket(g.segment_half_widths.shape[0], 0),
                            bucket(g.box_lows.shape[0], 0))


def pad_geometry(geometry: Geometry, capacity: ObstacleCapacity, dim: int) -> Geometry:
    """`geometry` with each kind of obstacle padded to `capacity` by far-away dummies.

    Raises:
        ValueError: If `geometry` holds more obstacles of a kind than `capacity`.
    """
    g = geometry
    counts = ObstacleCapacity(g.circle_radii.shape[0], g.segment_half_widths.shape[0],
                              g.box_lows.shape[0])
    for name, have, room in zip(ObstacleCapacity._fields, counts, capacity):
        if have > room:
            raise ValueError(f"`geometry` holds {have} {name}, more than the capacity {room}")
    far = np.full(dim, _FAR)
    zero = np.zeros(())
    return Geometry(
        circle_centers=_pad(np.asarray(g.circle_centers, np.float64).reshape(-1, dim),
                            capacity.circles, far),
        circle_radii=_pad(np.asarray(g.circle_radii, np.float64), capacity.circles, zero),
        segment_starts=_pad(np.asarray(g.segment_starts, np.float64).reshape(-1, dim),
                            capacity.segments, far),
        segment_ends=_pad(np.asarray(g.segment_ends, np.float64).reshape(-1, dim),
                          capacity.segments, far),
        segment_half_widths=_pad(np.asarray(g.segment_half_widths, np.float64),
                                 capacity.segments, zero),
        box_lows=_pad(np.asarray(g.box_lows, np.float64).reshape(-1, dim), capacity.boxes, far),
        box_highs=_pad(np.asarray(g.box_highs, np.float64).reshape(-1, dim), capacity.boxes,
                       far),
        room=g.room)


class ProgramSpec(NamedTuple):
    """The static part of a re-plan program (hashable: equal specs share one compiled program)."""

    n_agents: int
    dim: int
    drag: float
    velocity_cost: float
    radius: float
    penalty_kind: str
    cutoff: float
    activation: str
    dtype: str
    n_times: int
    boundary_weight: float
    steps: int
    learning_rate: float
    n_out: int
    full_horizon: float

    def problem(self, geometry: Geometry) -> ControlProblem:
        """The control problem with `geometry` (traced); its boundary is the latent's."""
        zero = np.zeros(2 * self.n_agents * self.dim)
        return ControlProblem(n_agents=self.n_agents, dim=self.dim, horizon=self.full_horizon,
                              drag=self.drag, velocity_cost=self.velocity_cost,
                              radius=self.radius, geometry=geometry, x0=zero, xT=zero,
                              penalty_kind=self.penalty_kind, cutoff=self.cutoff)


_TRACES = [0]  # traces of every re-plan program so far (each trace is one compilation)


def _loss(spec: ProgramSpec, params: Any, inputs: ReplanInputs, s: jax.Array,
          problem: ControlProblem) -> tuple[jax.Array, jax.Array]:
    x, p, xdot, pdot = window_trajectory(params, inputs.latent, s, inputs.horizon, inputs.elapsed,
                                         spec.full_horizon, spec.activation)
    rx, rp = hamiltonian_residuals(problem, x, p, xdot, pdot, inputs.eps, inputs.l)
    loss = (jnp.mean(rx**2) + jnp.mean(rp**2)
            + spec.boundary_weight * boundary_error(x, inputs.latent))
    h = jax.vmap(problem.constraints)(jax.lax.stop_gradient(x))
    return loss, jnp.min(h)


@partial(jax.jit, static_argnums=0)
def _program(spec: ProgramSpec, params: Any, inputs: ReplanInputs) -> ReplanOutput:
    _TRACES[0] += 1  # runs once per trace
    problem = spec.problem(inputs.geometry)
    adam = optax.adam(spec.learning_rate)
    dtype = jnp.dtype(spec.dtype)

    def step(_: jax.Array, carry: tuple[Any, Any, jax.Array]) -> tuple[Any, Any, jax.Array]:
        p_, opt, key = carry
        key, sub = jax.random.split(key)
        s = sample_times(sub, spec.n_times, inputs.horizon, dtype)
        (loss, _), grads = jax.value_and_grad(partial(_loss, spec), has_aux=True)(
            p_, inputs, s, problem)
        updates, opt_new = adam.update(grads, opt, p_)
        new = optax.apply_updates(p_, updates)
        ok = jnp.isfinite(loss) & jnp.isfinite(optax.tree.norm(grads))
        keep = lambda a, b: jax.tree_util.tree_map(  # noqa: E731
            lambda u, v: jnp.where(ok, u, v), a, b)
        return keep(new, p_), keep(opt_new, opt), key

    steps = jnp.clip(inputs.steps, 1, spec.steps)
    params, _, _ = jax.lax.fori_loop(0, steps, step, (params, adam.init(params), inputs.key))
    s = jnp.linspace(0.0, 1.0, spec.n_out, dtype=dtype) * inputs.horizon
    loss, h_min = _loss(spec, params, inputs, s, problem)
    x, p, _, _ = window_trajectory(params, inputs.latent, s, inputs.horizon, inputs.elapsed,
                                   spec.full_horizon, spec.activation)
    return ReplanOutput(params=params, loss=loss, h_min=h_min, x=x, p=p)


class ReplanProgram:
    """The compiled re-plan of one drone count: up to `steps` Adam steps, then the samples.

    Programs of equal static parts (:class:`ProgramSpec`) share one compiled program;
    :attr:`n_traces` counts the traces (compilations) that this program's runs caused.

    Args:
        scenario: Any scenario of the family (its dim, drag, velocity cost, radius and
            drone count are the program's; its horizon is the network's clock T).
        config: The network's config (activation, dtype, time samples, latent grid,
            boundary weight, penalty kind).
        steps: The most Adam steps of a re-plan (the small budget); each run may ask for
            fewer (``inputs(..., steps=n)``) without a new compilation.
        learning_rate: Adam's learning rate.
        margin: Radius inflation of the constraints.
        n_out: Uniform output times of each re-plan's plan (both ends included).
        full_horizon: The network's clock T (default the scenario's horizon).
    """

    def __init__(self, scenario: Scenario, config: TSympOCNetConfig, *, steps: int,
                 learning_rate: float, margin: float = 0.0, n_out: int = 201,
                 full_horizon: float | None = None):
        steps = check_int("steps", steps, minimum=1)
        learning_rate = check_float("learning_rate", learning_rate, minimum=0, exclusive=True)
        n_out = check_int("n_out", n_out, minimum=3)
        margin = check_float("margin", margin, minimum=0)
        self.config, self.margin = config, margin
        self.full_horizon = float(scenario.horizon if full_horizon is None else full_horizon)
        self.dtype = jnp.dtype(config.dtype)
        self.spec = ProgramSpec(
            n_agents=scenario.n_agents, dim=scenario.dim, drag=scenario.drag,
            velocity_cost=scenario.velocity_cost, radius=scenario.radius + margin,
            penalty_kind=config.penalty, cutoff=config.penalty_cutoff,
            activation=config.activation, dtype=config.dtype, n_times=config.n_times,
            boundary_weight=config.boundary_weight, steps=steps, learning_rate=learning_rate,
            n_out=n_out, full_horizon=self.full_horizon)
        self.n_traces = 0

    def inputs(self, scenario: Scenario, capacity: ObstacleCapacity, eps: float, l: float,
               key: jax.Array, steps: int | None = None) -> ReplanInputs:
        """The traced inputs of re-planning `scenario` (its horizon is T_r).

        `steps`: the Adam steps of this run, 1 to the program's (None: the program's).

        Raises:
            ValueError: If `steps` is outside 1 .. the program's steps.
        """
        steps = (self.spec.steps if steps is None
                 else check_int("steps", steps, minimum=1, maximum=self.spec.steps))
        problem = ControlProblem.from_scenario(scenario, margin=self.margin,
                                               **self.config.problem_options())
        cast = lambda a: jnp.asarray(a, self.dtype)  # noqa: E731
        geometry = pad_geometry(scenario.geometry(), capacity, scenario.dim)
        geometry = jax.tree_util.tree_map(cast, geometry)
        return ReplanInputs(latent=latent_by_steps(problem, self.config.latent_grid, self.dtype),
                            horizon=cast(scenario.horizon),
                            elapsed=cast(self.full_horizon - scenario.horizon),
                            eps=cast(eps), l=cast(l), geometry=geometry, key=key,
                            steps=jnp.asarray(steps, jnp.int32))

    def run(self, params: Any, inputs: ReplanInputs) -> ReplanOutput:
        """Runs the compiled re-plan (compiling it on the first call of a spec and shape)."""
        before = _TRACES[0]
        out = _program(self.spec, params, inputs)
        self.n_traces += _TRACES[0] - before
        return out
