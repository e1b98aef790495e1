"""Shooting-method validator: solve the Hamiltonian BVP from a plan's p(0).

The planner's output claims to solve the Hamiltonian two-point boundary value
problem of :class:`~planners.problem.ControlProblem`,

    x' = dH/dp,  p' = -dH/dx,  x(0) = x0,  x(T) = xT,   H = H_{eps,l},

so an independent check is single shooting: integrate the initial value
problem from (x0, p0) with a tight-tolerance integrator (scipy ``solve_ivp``,
DOP853 by default, float64 JAX vector field), and solve the shooting equation
S(p0) = x(T; p0) - xT = 0 by a damped Newton method whose Jacobian
dx(T)/dp0 comes from the variational equations S' = J(z) S, integrated
alongside (forward mode, :func:`jax.linearize`). Started from the plan's p(0),
Newton finds the nearby exact solution; the distance between that trajectory
and the plan's, on the plan's own time grid, is the validation figure.

Non-smoothness. The published penalty U = max(0, max_i beta_l(h_i)) is only
piecewise smooth: p' jumps where the active constraint (the arg max) switches
and where U hits the floor 0. The trajectory stays continuous (x' = dH/dp does
not jump; only p' does), the adaptive integrator resolves the switches by step
rejection, and the variational equations omit the saltation terms at the
switches, which are O(eps) small. Newton then converges linearly rather than
quadratically near a switch, which is why it is damped (Armijo backtracking on
|S|, :func:`planners.validation.newton.damped_newton`) and started from the plan's
p(0), not from an arbitrary guess.

Layouts: the problem's x = (all positions, all velocities) and p likewise
(:mod:`tsymp_env.dynamics`); a plan's costates (K, M, 2 dim) hold per drone the
position block then the velocity block. :func:`plan_costates_flat` and
:func:`flat_to_plan_costates` convert between them.
"""

from __future__ import annotations

import math
import time
from typing import Any, NamedTuple

import jax
import numpy as np

from planners.plan import Plan, validate_plan
from planners.problem import ControlProblem
from planners.validation.flows import _Flow
from planners.validation.newton import damped_newton
from tsymp_env.checks import check_choice, check_float, check_int

__all__ = [
    "ShootingReport",
    "ShootingSolution",
    "flat_to_plan_costates",
    "plan_costates_flat",
    "plan_penalty_parameters",
    "solve_shooting",
    "validate_by_shooting",
]

_METHODS = ("jax_dopri5", "DOP853", "RK45", "RK23", "Radau", "BDF", "LSODA")


class ShootingSolution(NamedTuple):
    """Result of :func:`solve_shooting`.

    Attributes:
        converged: Whether |x(T) - xT| <= `tol` was reached.
        p0: The final initial costate, shape (n,) in the problem's layout.
        residual_norm: |x(T; p0) - xT| (Euclidean) at the returned p0.
        initial_residual_norm: The same at the starting guess (how far the guess misses).
        iterations: Newton iterations taken.
        times: Output times, shape (K,).
        states: (x, p) on `times`, shape (K, 2 n).
        message: What happened, phrased as a fix where it failed.
    """

    converged: bool
    p0: np.ndarray
    residual_norm: float
    initial_residual_norm: float
    iterations: int
    times: np.ndarray
    states: np.ndarray
    message: str


class ShootingReport(NamedTuple):
    """Result of :func:`validate_by_shooting`: the shooting solution beside the plan.

    Attributes:
        converged: Whether Newton reached |x(T) - xT| <= `tol`.
        p0: Converged initial costate, shape (n,) in the problem's layout.
        plan_p0: The plan's p(0) in the same layout (the starting guess).
        residual_norm: |x(T) - xT| of the shooting solution.
        initial_residual_norm: |x(T) - xT| when integrating from the plan's p(0) unchanged.
        max_position_gap: max over the plan's times and drones of |w_shoot - w_plan|.
        max_costate_gap: max over the plan's times of the largest entry of |p_shoot - p_plan|.
        times: The plan's time grid, shape (K,).
        positions: Shooting trajectory, shape (K, M, dim).
        velocities: Shape (K, M, dim).
        costates: Shape (K, M, 2 dim), the plan's layout.
        eps: Penalty weight used.
        l: Penalty width used.
        iterations: Newton iterations.
        runtime_s: Wall-clock seconds (compilation included).
        message: Solver message.
    """

    converged: bool
    p0: np.ndarray
    plan_p0: np.ndarray
    residual_norm: float
    initial_residual_norm: float
    max_position_gap: float
    max_costate_gap: float
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    costates: np.ndarray
    eps: float
    l: float
    iterations: int
    runtime_s: float
    message: str


def plan_costates_flat(costates: np.ndarray) -> np.ndarray:
    """Plan costates (..., M, 2 dim) to the problem's flat layout (..., 2 M dim)."""
    costates = np.asarray(costates, np.float64)
    d = costates.shape[-1] // 2
    lead = costates.shape[:-2]
    return np.concatenate([costates[..., :d].reshape(*lead, -1),
                           costates[..., d:].reshape(*lead, -1)], axis=-1)


def flat_to_plan_costates(p: np.ndarray, n_agents: int, dim: int) -> np.ndarray:
    """Inverse of :func:`plan_costates_flat`: (..., 2 M dim) to (..., M, 2 dim)."""
    p = np.asarray(p, np.float64)
    lead = p.shape[:-1]
    half = n_agents * dim
    pos = p[..., :half].reshape(*lead, n_agents, dim)
    vel = p[..., half:].reshape(*lead, n_agents, dim)
    return np.concatenate([pos, vel], axis=-1)


def plan_penalty_parameters(plan: Plan, eps: float | None = None,
                            l: float | None = None) -> tuple[float, float]:
    """The (eps, l) to validate `plan` with: the explicit values, else ``plan.meta``'s.

    Raises:
        ValueError: If a value is neither given nor recorded in the meta (a plan of a
            planner without a penalty schedule, e.g. IPOPT), or is not a finite number > 0.
    """
    values = []
    for name, given in (("eps", eps), ("l", l)):
        value = given if given is not None else getattr(plan.meta, name)
        if value is None:
            raise ValueError(f"`{name}` was not given and the plan lacks it: its meta "
                             f"(planner {plan.meta.planner!r}) records no final penalty "
                             f"`meta.{name}`; pass {name}=<final penalty value>")
        values.append(check_float(name, value, minimum=0, exclusive=True))
    return values[0], values[1]


def _check_options(method: str, rtol: float, atol: float, tol: float,
                   max_iterations: int, segments: int) -> None:
    check_choice("method", method, _METHODS)
    for name, value in (("rtol", rtol), ("atol", atol), ("tol", tol)):
        check_float(name, value, minimum=0, exclusive=True, finite=False)
    for name, value, low in (("max_iterations", max_iterations, 0), ("segments", segments, 1)):
        check_int(name, value, minimum=low)


def _check_penalty(eps: Any, l: Any) -> None:
    for name, value in (("eps", eps), ("l", l)):
        check_float(name, value, minimum=0, exclusive=True)


def solve_shooting(problem: ControlProblem, p0: Any, *, eps: float, l: float,
                   times: Any | None = None, method: str = "jax_dopri5", rtol: float = 1e-10,
                   atol: float = 1e-12, tol: float = 1e-6, max_iterations: int = 25,
                   segments: int = 1, guess_times: Any | None = None,
                   guess_states: Any | None = None) -> ShootingSolution:
    """Shooting for the Hamiltonian BVP of `problem` from the guess `p0`.

    ``segments=1`` is single shooting: the unknown is p0 alone and the residual
    x(T; p0) - xT. With ``segments=N > 1`` it is multiple shooting on N equal time
    segments: the unknowns are p0 and the phase-space states (x, p) at the N - 1
    interior nodes (initial guess from `guess_states`, e.g. the plan's own (x, p)),
    the residuals the N - 1 continuity gaps plus x(T) - xT. It enlarges Newton's
    basin where the penalty makes the initial value problem sensitive (close to a
    wall or obstacle the linearised flow grows like exp(t (eps / h^2)^(1/4))).

    Args:
        problem: The control problem (second- or first-order).
        p0: Initial costate guess, shape (n,) in the problem's layout.
        eps: Penalty weight eps > 0 of H_{eps,l}.
        l: Penalty width l > 0.
        times: Output times in [0, T], shape (K,); 1001 uniform points if None.
        method: ``solve_ivp`` integrator.
        rtol: Relative integrator tolerance.
        atol: Absolute integrator tolerance.
        tol: Convergence threshold on the residual norm (|x(T) - xT| plus the
            continuity gaps for multiple shooting).
        max_iterations: Newton iterations at most (0: only integrate from the guess).
        segments: Number of shooting segments N >= 1.
        guess_times: Times of `guess_states`, shape (K',); needed when segments > 1.
        guess_states: Guess of (x, p) on `guess_times`, shape (K', 2 n).

    Returns:
        The :class:`ShootingSolution`; ``converged`` is False (with a message) rather
        than an exception when Newton fails.

    Raises:
        ValueError: On a `p0` or guess of the wrong shape or non-finite, or invalid options.
    """
    _check_options(method, rtol, atol, tol, max_iterations, segments)
    _check_penalty(eps, l)
    n, horizon = problem.state_dim, float(problem.horizon)
    guess = np.asarray(p0, dtype=np.float64)
    if guess.shape != (n,):
        raise ValueError(f"`p0` must have shape ({n},) for this problem, got {guess.shape}")
    if not np.all(np.isfinite(guess)):
        raise ValueError(f"`p0` must be finite, got {guess.tolist()!r}")
    t_out = _output_times(times, horizon)
    nodes = np.linspace(0.0, horizon, segments + 1)
    unknowns = _initial_unknowns(guess, nodes, guess_times, guess_states)
    with jax.enable_x64(True):
        system = _ShootingSystem(_Flow(problem, nodes, t_out, float(eps), float(l), method,
                                       float(rtol), float(atol)), problem.x0, problem.xT)
        newton = damped_newton(system.residual, system.linearize, unknowns, tol=tol,
                               max_iterations=max_iterations)
        if newton.status == "residual_failed":
            return ShootingSolution(False, guess, math.inf, math.inf, 0, t_out,
                                    np.full((t_out.size, 2 * n), np.nan),
                                    _MESSAGES["residual_failed"])
        states = system.flow.dense(system.starts(newton.x))
    message = _MESSAGES[newton.status].format(norm=newton.residual_norm, tol=tol,
                                              max_iterations=max_iterations)
    return ShootingSolution(newton.converged, newton.x[:n].copy(), newton.residual_norm,
                            newton.initial_residual_norm, newton.iterations, t_out, states,
                            message)


# solve_shooting's message for each status of damped_newton, phrased as a fix.
_MESSAGES = {
    "converged": "converged",
    "residual_failed": ("the initial value problem from the guess failed (left the room by "
                        "far, blew up or the integrator failed); start from a closer costate, "
                        "use more `segments`, or a larger `l`"),
    "linearization_failed": ("variational integration failed; try a tighter `rtol` or "
                             "method='Radau'"),
    "stalled": ("Newton stalled at residual {norm:.3e} (no descent along the Newton step); "
                "start from a closer costate or use more `segments`"),
    "max_iterations": ("not converged in {max_iterations} Newton iterations: residual "
                       "{norm:.3e} > tol = {tol:.1e}; raise `max_iterations` or `tol`"),
}


def _output_times(times: Any | None, horizon: float) -> np.ndarray:
    """The output times (1001 uniform ones if None), checked and clipped to [0, T]."""
    t_out = np.linspace(0.0, horizon, 1001) if times is None else np.asarray(times, np.float64)
    if t_out.ndim != 1 or t_out.size < 2 or np.any(np.diff(t_out) <= 0) \
            or t_out[0] < -1e-9 or t_out[-1] > horizon + 1e-9:
        raise ValueError(f"`times` must increase strictly inside [0, {horizon}], got shape "
                         f"{t_out.shape}")
    return np.clip(t_out, 0.0, horizon)


def _initial_unknowns(guess: np.ndarray, nodes: np.ndarray, guess_times: Any | None,
                      guess_states: Any | None) -> np.ndarray:
    """p0, then for multiple shooting the guessed (x, p) at the interior nodes."""
    if nodes.size == 2:
        return guess
    n = guess.size
    if guess_times is None or guess_states is None:
        raise ValueError("`segments` > 1 needs `guess_times` and `guess_states` (the "
                         "guess of (x, p) at the interior nodes), got None")
    gt, gs = np.asarray(guess_times, np.float64), np.asarray(guess_states, np.float64)
    if gt.ndim != 1 or gs.shape != (gt.size, 2 * n) or not np.all(np.isfinite(gs)):
        raise ValueError(f"`guess_states` must be finite with shape ({gt.size}, {2 * n}) "
                         f"matching `guess_times` {gt.shape}, got {gs.shape}")
    interior = np.stack([np.interp(nodes[1:-1], gt, gs[:, j]) for j in range(2 * n)], -1)
    return np.concatenate([guess, interior.ravel()])


class _ShootingSystem:
    """The shooting equations of one flow: continuity gaps, then x(T) - xT.

    The unknowns u are p0 followed by the (x, p) of the N - 1 interior nodes.
    """

    def __init__(self, flow: _Flow, x0: np.ndarray, xT: np.ndarray):
        self.flow, self.x0, self.xT = flow, x0, xT
        self.n, self.segments = x0.size, flow.nodes.size - 1

    def starts(self, u: np.ndarray) -> np.ndarray:
        """The phase-space state at the start of every segment, shape (N, 2 n)."""
        n = self.n
        return np.concatenate([np.concatenate([self.x0, u[:n]])[None],
                               u[n:].reshape(self.segments - 1, 2 * n)])

    def residual(self, u: np.ndarray) -> np.ndarray | None:
        """The residual at `u`, or None where the integration fails."""
        out = self._evaluate(u, False)
        return None if out is None else out[0]

    def linearize(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The residual and its Jacobian (variational equations), or None on failure."""
        return self._evaluate(u, True)

    def _evaluate(self, u: np.ndarray, jacobian: bool) -> Any:
        n, segments = self.n, self.segments
        zs = self.starts(u)
        out = self.flow.ends(zs, jacobian)
        if out is None:
            return None
        ends = out[:, :2 * n]
        r = np.concatenate([(ends[:-1] - zs[1:]).ravel(), ends[-1, :n] - self.xT])
        if not jacobian:
            return r, None
        sens = out[:, 2 * n:].reshape(segments, 2 * n, 2 * n)
        jac = np.zeros((r.size, u.size))
        for j, phi in enumerate(sens):
            last = j == segments - 1
            rows = slice(2 * n * j, 2 * n * j + (n if last else 2 * n))
            block = phi[:n] if last else phi
            if j == 0:
                jac[rows, :n] = block[:, n:]  # only p0 is free in the first state
            else:
                cols = n + 2 * n * (j - 1)
                jac[rows, cols:cols + 2 * n] = block
            if not last:
                cols = n + 2 * n * j
                jac[rows, cols:cols + 2 * n] -= np.eye(2 * n)
        return r, jac


def validate_by_shooting(plan: Plan, *, eps: float | None = None, l: float | None = None,
                         margin: float | None = None, method: str = "jax_dopri5",
                         rtol: float = 1e-10, atol: float = 1e-12, tol: float = 1e-6,
                         max_iterations: int = 25, segments: int = 1) -> ShootingReport:
    """Validates `plan` against the single-shooting solution started from its p(0).

    Args:
        plan: A plan (validated here) with costates in the plan layout.
        eps: Penalty weight; default the plan meta's final value.
        l: Penalty width; default the plan meta's final value.
        margin: Radius inflation of the constraints; default the plan's (0 if unrecorded).
        method: ``solve_ivp`` integrator.
        rtol: Relative integrator tolerance.
        atol: Absolute integrator tolerance.
        tol: Newton's threshold on |x(T) - xT|.
        max_iterations: Newton iterations at most.
        segments: 1 for single shooting from the plan's p(0); N > 1 for multiple
            shooting whose interior nodes start at the plan's own (x, p).

    Returns:
        The :class:`ShootingReport`, gaps measured on the plan's time grid.

    Raises:
        ValueError: On an invalid plan, missing or invalid eps/l, a negative margin,
            or invalid solver options.
    """
    start = time.perf_counter()
    plan = validate_plan(plan, "plan")
    eps_v, l_v = plan_penalty_parameters(plan, eps, l)
    margin_v = plan.margin if margin is None else margin
    scenario = plan.scenario
    config = plan.meta.config or {}  # the planner's penalty (else the published max)
    penalty = {name: config[key] for key, name in (("penalty", "penalty_kind"),
                                                   ("penalty_cutoff", "cutoff")) if key in config}
    problem = ControlProblem.from_scenario(scenario, margin=margin_v, **penalty)
    m, d = scenario.n_agents, scenario.dim
    plan_p = plan_costates_flat(plan.costates)
    plan_x = np.concatenate([plan.positions.reshape(len(plan.times), -1),
                             plan.velocities.reshape(len(plan.times), -1)], axis=-1)
    sol = solve_shooting(problem, plan_p[0], eps=eps_v, l=l_v, times=plan.times, method=method,
                         rtol=rtol, atol=atol, tol=tol, max_iterations=max_iterations,
                         segments=segments, guess_times=plan.times,
                         guess_states=np.concatenate([plan_x, plan_p], axis=-1))
    n = problem.state_dim
    x, p = sol.states[:, :n], sol.states[:, n:]
    positions = problem.positions(x)
    velocities = problem.velocities(x)
    gap_w = float(np.max(np.linalg.norm(positions - plan.positions, axis=-1)))
    gap_p = float(np.max(np.abs(p - plan_p)))
    return ShootingReport(
        converged=sol.converged, p0=sol.p0, plan_p0=plan_p[0], residual_norm=sol.residual_norm,
        initial_residual_norm=sol.initial_residual_norm, max_position_gap=gap_w,
        max_costate_gap=gap_p, times=sol.times, positions=positions, velocities=velocities,
        costates=flat_to_plan_costates(p, m, d), eps=eps_v, l=l_v, iterations=sol.iterations,
        runtime_s=time.perf_counter() - start, message=sol.message)
