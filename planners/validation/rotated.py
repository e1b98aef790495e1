"""Validation of a four-drone plan by a rotated single-drone shooting solution.

The paper (section 4.1, four agents) found that shooting does not converge well for
the 32-dimensional Hamiltonian ODE of four drones, so it shot for ONE drone (the
circle, no drone-drone constraint h_2), then rotated that solution by 90, 180 and
270 degrees to obtain all four and compared it with the network's plan. This module
does exactly that:

1. :func:`quarter_turn_of` checks that the scenario is invariant under a quarter turn
   R that maps drone i's start, goal and boundary velocities to drone i+1's (the
   corners of ``four_agents`` in their built-in order, clockwise) and that walls and
   obstacles are invariant (their clearances at R w equal those at w). Drag is
   componentwise (v*|v|), which commutes with quarter turns (not with general
   rotations).
2. :func:`single_agent_scenario` keeps drone 0 with everything else (room, circle,
   drag, velocity cost, horizon): no pair constraints.
3. :func:`validate_by_rotation` shoots for that drone (the validator of
   :mod:`planners.validation.shooting`, from the plan's costate rotated back to drone 0 and
   averaged over the four drones: the plan's symmetric part), rotates the solution
   (:func:`rotate_single_agent`), and reports the largest position gap to the plan.

Penalty weight. With the published penalty U = max over ALL constraints of all
drones, a symmetric solution has the four drones tied in the max at every time; the
Filippov (sliding) solution of such a tie shares the penalty force equally, so the
symmetric four-drone solution is the rotated single-drone one for eps / 4, not eps
(``eps_scale=0.25``). ``eps_scale=1`` (default) is the paper's literal recipe (the
single drone with the final stage's eps and l); with the "sum" penalty, and pairs
beyond its cut-off, the four-drone problem separates and ``eps_scale=1`` is exact.
The benchmark reports both.
"""

from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import numpy as np

from planners.plan import Plan, validate_plan
from planners.problem import ControlProblem
from planners.validation.shooting import plan_penalty_parameters, solve_shooting
from tsymp_env.checks import check_float
from tsymp_env.geometry import obstacle_clearances, wall_clearances
from tsymp_env.metrics import published_cost
from tsymp_env.scenario import Scenario

__all__ = ["RotationReport", "quarter_turn", "quarter_turn_of", "rotate_single_agent",
           "single_agent_scenario", "validate_by_rotation"]

_TOL = 1e-9


def quarter_turn(sense: int = -1) -> np.ndarray:
    """The 2-D quarter turn: clockwise (x, y) -> (y, -x) for `sense` -1, else counter-clockwise."""
    if sense not in (-1, 1):
        raise ValueError(f"`sense` must be -1 (clockwise) or 1 (counter-clockwise), "
                         f"got {sense!r}")
    return np.array([[0.0, -1.0], [1.0, 0.0]]) * sense


def _invariant_geometry(scenario: Scenario, rotation: np.ndarray) -> bool:
    """Walls and obstacles give the same sorted clearances at w and at R w (64 test points)."""
    span = 1.0 if scenario.room is None else float(np.max(np.abs(scenario.room)))
    points = np.random.default_rng(0).uniform(-span, span, (64, 2)).astype(np.float32)
    geometry = scenario.geometry()

    def clearances(w: np.ndarray) -> np.ndarray:
        parts = [np.asarray(wall_clearances(w, geometry.room, scenario.radius)),
                 np.asarray(obstacle_clearances(w, geometry, scenario.radius))]
        return np.concatenate([np.sort(a, axis=-1) for a in parts], axis=-1)

    return bool(np.allclose(clearances(points), clearances(points @ rotation.T), atol=1e-6))


def quarter_turn_of(scenario: Scenario) -> np.ndarray:
    """The quarter turn R with drone i+1 = R drone i (mod 4) that leaves `scenario` invariant.

    Raises:
        ValueError: If `scenario` is not 2-D with 4 drones, or no quarter turn maps each
            drone's start, goal and boundary velocities to the next drone's, or the walls
            and obstacles are not invariant under it.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"`scenario` must be a Scenario, got {type(scenario).__name__}")
    if scenario.dim != 2 or scenario.n_agents != 4:
        raise ValueError(f"`scenario` must be 2-D with 4 drones for the rotation check, got "
                         f"dim={scenario.dim}, n_agents={scenario.n_agents} "
                         f"({scenario.name!r})")
    boundary = np.stack([scenario.starts, scenario.goals, scenario.start_velocities,
                         scenario.goal_velocities])  # (4 kinds, 4 drones, 2)
    for sense in (-1, 1):
        rotation = quarter_turn(sense)
        if np.allclose(np.roll(boundary, -1, axis=1), boundary @ rotation.T, atol=_TOL):
            if not _invariant_geometry(scenario, rotation):
                raise ValueError(f"`scenario` {scenario.name!r}: the quarter turn maps each "
                                 f"drone's boundary to the next drone's but the walls or "
                                 f"obstacles are not invariant under it")
            return rotation
    raise ValueError(f"`scenario` {scenario.name!r} is not quarter-turn symmetric: no quarter "
                     f"turn R gives drone i+1 = R drone i for the starts {scenario.starts.tolist()}"
                     f", goals and boundary velocities (order the drones round the centre)")


def single_agent_scenario(scenario: Scenario, agent: int = 0) -> Scenario:
    """`scenario` with only drone `agent` (room, obstacles, drag, costs unchanged)."""
    if isinstance(agent, bool) or not isinstance(agent, (int, np.integer)) \
            or not 0 <= agent < scenario.n_agents:
        raise ValueError(f"`agent` must be an int in [0, {scenario.n_agents}), got {agent!r}")
    pick = slice(int(agent), int(agent) + 1)
    return dataclasses.replace(
        scenario, name=f"{scenario.name}_drone{agent}", starts=scenario.starts[pick],
        goals=scenario.goals[pick], start_velocities=scenario.start_velocities[pick],
        goal_velocities=scenario.goal_velocities[pick])


def rotate_single_agent(rotation: np.ndarray, *arrays: np.ndarray,
                        n_agents: int = 4) -> tuple[np.ndarray, ...]:
    """Drone i = R^i drone 0, for arrays of one drone.

    Args:
        rotation: The quarter turn R, shape (2, 2).
        *arrays: Single-drone arrays, shape (K, 1, 2) (positions, velocities, controls)
            or (K, 1, 4) (costates: position block then velocity block, each rotated).
        n_agents: Drones in the result.

    Returns:
        One array per input, shape (K, n_agents, 2) or (K, n_agents, 4).

    Raises:
        ValueError: On a wrong shape or a rotation that is not orthogonal.
    """
    rotation = np.asarray(rotation, np.float64)
    if rotation.shape != (2, 2) or not np.allclose(rotation @ rotation.T, np.eye(2)):
        raise ValueError(f"`rotation` must be an orthogonal (2, 2) matrix, got "
                         f"{rotation.tolist()}")
    out = []
    for k, a in enumerate(arrays):
        a = np.asarray(a, np.float64)
        if a.ndim != 3 or a.shape[1] != 1 or a.shape[2] not in (2, 4):
            raise ValueError(f"`arrays[{k}]` must have shape (K, 1, 2) or (K, 1, 4), got "
                             f"{a.shape}")
        blocks = a[:, 0].reshape(len(a), -1, 2)  # (K, 1 or 2 blocks, 2)
        agents = [blocks @ np.linalg.matrix_power(rotation, i).T for i in range(n_agents)]
        out.append(np.stack(agents, axis=1).reshape(len(a), n_agents, a.shape[2]))
    return tuple(out)


def _rotate_back(rotation: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Mean over drones i of R^-i drone i: the plan's symmetric part, shape (K, 1, d)."""
    k, m, d = a.shape
    blocks = a.reshape(k, m, -1, 2)
    back = [blocks[:, i] @ np.linalg.matrix_power(rotation, -i).T for i in range(m)]
    return np.mean(back, axis=0).reshape(k, 1, d)


class RotationReport(NamedTuple):
    """Result of :func:`validate_by_rotation`.

    Attributes:
        converged: Whether the single-drone shooting reached |residual| <= `tol`.
        max_position_gap: max over times and drones of |w_rotated - w_plan|.
        agent_gaps: That maximum per drone, shape (4,).
        plan_asymmetry: max over times and drones of |R^-i w_i - mean|: how far the plan is
            from its own symmetric part (0 for an exactly symmetric plan).
        segments: Shooting segments of the reported solve (1 first, more if it failed).
        residual_norm: Shooting residual.
        initial_residual_norm: Residual at the guess.
        iterations: Newton iterations.
        eps: Penalty weight used (the plan's final eps times `eps_scale`).
        l: Penalty width used.
        single_cost: The single drone's cost (published 200-point method).
        positions: The rotated solution, shape (K, 4, 2) on the plan's times.
        velocities: Shape (K, 4, 2).
        costates: Shape (K, 4, 4).
        runtime_s: Wall-clock seconds.
        message: Solver message.
    """

    converged: bool
    max_position_gap: float
    agent_gaps: np.ndarray
    plan_asymmetry: float
    segments: int
    residual_norm: float
    initial_residual_norm: float
    iterations: int
    eps: float
    l: float
    single_cost: float
    positions: np.ndarray
    velocities: np.ndarray
    costates: np.ndarray
    runtime_s: float
    message: str


def validate_by_rotation(plan: Plan, *, eps: float | None = None, l: float | None = None,
                         eps_scale: float = 1.0, segments: tuple[int, ...] = (1, 10),
                         tol: float = 1e-6, max_iterations: int = 30,
                         method: str = "jax_dopri5") -> RotationReport:
    """Validates a quarter-turn-symmetric four-drone `plan` by rotated single-drone shooting.

    Args:
        plan: A plan of a quarter-turn-symmetric scenario (see :func:`quarter_turn_of`).
        eps: Penalty weight; default the plan meta's final value.
        l: Penalty width; default the plan meta's final value.
        eps_scale: Factor on eps for the single drone (1: the paper's recipe; 0.25: the
            share of the published max penalty in a four-way tie, see the module docstring).
        segments: Shooting segment counts tried in order until one converges.
        tol: Newton's threshold on the residual.
        max_iterations: Newton iterations at most per attempt.
        method: Integrator (see :func:`planners.validation.shooting.solve_shooting`).

    Returns:
        The :class:`RotationReport`; the gap is measured on the plan's times.

    Raises:
        ValueError: On an invalid plan, a scenario that is not quarter-turn symmetric,
            a non-positive `eps_scale`, or empty/invalid `segments`.
    """
    start = time.perf_counter()
    plan = validate_plan(plan, "plan")
    eps_scale = check_float("eps_scale", eps_scale, minimum=0, exclusive=True)
    segments = tuple(segments)
    if not segments or any(isinstance(s, bool) or not isinstance(s, int) or s < 1
                           for s in segments):
        raise ValueError(f"`segments` must be a non-empty tuple of ints >= 1, got {segments!r}")
    scenario = plan.scenario
    rotation = quarter_turn_of(scenario)
    eps_v, l_v = plan_penalty_parameters(plan, eps, l)
    config = plan.meta.config or {}
    single = single_agent_scenario(scenario)
    problem = ControlProblem.from_scenario(single, margin=plan.margin,
                                           penalty_kind=config.get("penalty", "max"),
                                           cutoff=config.get("penalty_cutoff", 0.1))
    w = _rotate_back(rotation, plan.positions)
    v = _rotate_back(rotation, plan.velocities)
    p = _rotate_back(rotation, plan.costates)
    # Single drone, M = 1: flat x = (w, v) and p = (p_w, p_v) equal the plan's layout.
    guess = np.concatenate([w[:, 0], v[:, 0], p[:, 0]], axis=-1)
    sol, used = None, segments[0]
    for used in segments:
        sol = solve_shooting(problem, p[0, 0], eps=eps_v * eps_scale, l=l_v, times=plan.times,
                             method=method, tol=tol, max_iterations=max_iterations,
                             segments=used, guess_times=plan.times, guess_states=guess)
        if sol.converged:
            break
    assert sol is not None  # segments is non-empty
    k = len(plan.times)
    x1, p1 = sol.states[:, :4], sol.states[:, 4:]
    pos, vel, cost = rotate_single_agent(rotation, x1[:, None, :2], x1[:, None, 2:],
                                         p1[:, None, :])
    gaps = np.max(np.linalg.norm(pos - plan.positions, axis=-1), axis=0)
    gaps = np.where(np.isfinite(gaps), gaps, np.inf)
    back = [plan.positions[:, i] @ np.linalg.matrix_power(rotation, -i).T for i in range(4)]
    asym = float(np.max(np.linalg.norm(np.stack(back, 1) - w, axis=-1)))
    single_cost = (published_cost(plan.times, x1[:, None, :2], single.drag,
                                  single.velocity_cost) if np.all(np.isfinite(x1)) else np.inf)
    return RotationReport(
        converged=sol.converged, max_position_gap=float(np.max(gaps)), agent_gaps=gaps,
        plan_asymmetry=asym, segments=used, residual_norm=sol.residual_norm,
        initial_residual_norm=sol.initial_residual_norm, iterations=sol.iterations,
        eps=eps_v * eps_scale, l=l_v, single_cost=float(single_cost), positions=pos,
        velocities=vel, costates=cost.reshape(k, 4, 4), runtime_s=time.perf_counter() - start,
        message=sol.message)
