"""Detours: grid routes for the drones whose remaining path a changed world blocks.

A warm-started re-plan (a few Adam steps from the previous network, or IPOPT from the
previous plan) stays near the route it starts from. When a pop-up obstacle closes a
corridor, that route has no feasible neighbour: the re-plan squeezes past the obstacle
and collides. :class:`RouteDetour` is the re-planning policy's fallback for that case
(``ReplanningPolicy(detour=RouteDetour())``):

- the drones whose remaining planned path comes closer than zero (true radius) to an
  obstacle or a wall of the world as it is now are *blocked*;
- each blocked drone gets a shortest route on a grid of the free space from where it is
  to its goal (:func:`planners.guesses.grid_routes`, the router of the maze's first
  guess), avoiding the cells near the other drones' paths; the others keep their paths;
- a blocked drone covers its route's arc length S as the cubic s(t) with s(0) = 0,
  s'(0) = the speed along the route's first direction (clamped at 0), s(T_r) = S and
  s'(T_r) = the goal speed along its last one; the plan's velocities and controls are the
  derivatives of a spline through those positions (:func:`path_spline`), clamped to the
  drones' velocities now and their goal velocities, with a knot every `knot_time`
  seconds, so a turn away from the current heading is spread over that time.

The policy checks the detour's clearance like any re-plan (pairs included) and flies it
only where it is clearer than the planner's re-plan. Nothing here is optimal: the
detour is a feasible path to the goals that the next scheduled re-plans may improve.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from planners.guesses.grid import free_clearance, grid_routes, polyline_at, smooth_route
from planners.guesses.timing import hermite_basis
from planners.plan import Plan, PlanMeta
from planners.policies.reference import path_spline
from planners.policies.replan_program import bucket_capacity, pad_geometry
from planners.problem import ControlProblem
from tsymp_env.checks import check_float, check_int
from tsymp_env.scenario import Scenario

__all__ = ["RouteDetour"]

def _arc_length_profile(tau: np.ndarray, length: float, horizon: float, start_speed: float,
                        goal_speed: float) -> np.ndarray:
    """s(tau): the cubic Hermite from (0, start_speed) to (length, goal_speed), in [0, length]."""
    h00, h10, h01, h11 = hermite_basis(tau)
    s = h10 * horizon * start_speed + h01 * length + h11 * horizon * goal_speed
    return np.clip(s, 0.0, length)


class RouteDetour:
    """Grid-route detours for blocked drones (see the module docstring).

    Args:
        margin: Clearance kept from obstacles and walls by the route, on top of the
            drone radius (the grid's cells closer than that are blocked).
        cell: Grid spacing of the router.
        n_points: Points of the detour plan's uniform time grid.
        knot_time: Seconds between the knots of the spline that times the paths.
        avoid_radius: Cells this close to another drone's path cost extra to route through.
        smoothing: Sweeps of :func:`planners.guesses.smooth_route` over each route (each
            keeps `margin`; 0: the grid's polyline as it is).

    Raises:
        ValueError: If a number is out of range.
    """

    def __init__(self, *, margin: float = 0.005, cell: float = 0.01, n_points: int = 201,
                 knot_time: float = 0.2, avoid_radius: float = 0.05, smoothing: int = 40):
        self.margin = check_float("margin", margin, minimum=0)
        self.cell = check_float("cell", cell, minimum=0, exclusive=True)
        self.n_points = check_int("n_points", n_points, minimum=3)
        self.knot_time = check_float("knot_time", knot_time, minimum=0, exclusive=True)
        self.avoid_radius = check_float("avoid_radius", avoid_radius, minimum=0)
        self.smoothing = check_int("smoothing", smoothing, minimum=0)

    def _problem(self, scenario: Scenario) -> ControlProblem:
        """The problem of `scenario` with its obstacles padded to a few sizes (so that a
        pop-up obstacle compiles no new clearance program inside a re-plan)."""
        problem = ControlProblem.from_scenario(scenario)
        g = problem.geometry
        padded = pad_geometry(g, bucket_capacity(g), scenario.dim)
        return ControlProblem(**{**problem.__dict__, "geometry": padded})

    def prepare(self, scenario: Scenario) -> None:
        """Compiles the router's clearance programs for `scenario` (with up to four
        circles added: pop-up obstacles, failed drones) and for all its drones or all but
        one, before an episode, so that no detour's latency includes a compilation."""
        if scenario.room is None:
            return
        problem = self._problem(scenario)
        (route,) = grid_routes(problem, margin=self.margin, cell=self.cell, order=[0])
        smooth_route(route, problem, margin=self.margin, iterations=1)
        for m in {scenario.n_agents, max(1, scenario.n_agents - 1)}:
            self.blocked(scenario, np.broadcast_to(scenario.starts[:m], (self.n_points, m,
                                                                         scenario.dim)))

    def blocked(self, scenario: Scenario, positions: np.ndarray,
                problem: ControlProblem | None = None) -> np.ndarray:
        """Which drones' path `positions` (K, M, dim) touches an obstacle or a wall of
        `scenario` (true radius): a bool mask, shape (M,). `problem`: its padded problem,
        if already built."""
        positions = np.asarray(positions, np.float64)
        k, m, d = positions.shape
        problem = self._problem(scenario) if problem is None else problem
        clear = free_clearance(positions.reshape(-1, d), problem).reshape(k, m)
        return np.min(clear, axis=0) < 0.0

    def plan(self, scenario: Scenario, times: np.ndarray, positions: np.ndarray,
             velocities: np.ndarray) -> Plan | None:
        """A detour plan of `scenario` from the current plan's remaining path.

        Args:
            scenario: The re-plan's scenario (from the state now to the goals in T_r).
            times: The current plan's remaining times, from 0 to T_r, shape (K,).
            positions: Its positions of the scenario's drones there, shape (K, M, dim).
            velocities: Its velocities there, shape (K, M, dim) (the slopes with which the
                path is interpolated onto the detour's grid).

        Returns:
            The detour plan on `n_points` uniform times of [0, T_r], or None when no drone
            is blocked or the scenario has no room (the router needs walls).

        Raises:
            ValueError: If `positions` does not fit the scenario, or a blocked drone has
                no grid route to its goal.
        """
        start = time.perf_counter()
        positions = np.asarray(positions, np.float64)
        velocities = np.asarray(velocities, np.float64)
        times = np.asarray(times, np.float64)
        m, d = scenario.n_agents, scenario.dim
        for name, a in (("positions", positions), ("velocities", velocities)):
            if a.shape != (len(times), m, d):
                raise ValueError(f"`{name}` must have shape (len(times), M, dim) = "
                                 f"({len(times)}, {m}, {d}), got {a.shape}")
        if scenario.room is None:
            return None
        horizon = scenario.horizon
        grid = np.linspace(0.0, horizon, self.n_points)
        out = CubicHermiteSpline(times, positions, velocities, axis=0)(np.clip(grid, 0.0,
                                                                             times[-1]))
        out[0] = scenario.starts  # the drones are where they are, not where the plan was
        problem = self._problem(scenario)
        blocked = self.blocked(scenario, out, problem)  # on the fixed grid: compiled once
        if not blocked.any():
            return None
        agents = [int(i) for i in np.flatnonzero(blocked)]
        kept = [out[:, i] for i in range(m) if not blocked[i]]
        routes = [smooth_route(r, problem, margin=self.margin, iterations=self.smoothing)
                  for r in grid_routes(problem, margin=self.margin, cell=self.cell,
                                       order=agents, avoid=kept,
                                       avoid_radius=self.avoid_radius)]
        tau = grid / horizon
        for i, route in zip(agents, routes):
            length = float(np.sum(np.linalg.norm(np.diff(route, axis=0), axis=1)))
            if length <= 1e-12:
                out[:, i] = scenario.goals[i]
                continue
            _, first, _ = polyline_at(route, np.zeros(1))
            _, last, _ = polyline_at(route, np.ones(1))
            s = _arc_length_profile(tau, length, horizon,
                                    max(0.0, float(scenario.start_velocities[i] @ first[0])),
                                    max(0.0, float(scenario.goal_velocities[i] @ last[0])))
            out[:, i] = polyline_at(route, s / length)[0]
        stride = max(1, int(round(self.knot_time / (grid[1] - grid[0]))))
        w, v, u = (np.empty_like(out) for _ in range(3))
        for mask, knots in ((blocked, stride), (~blocked, 1)):  # the others' paths as they were
            if mask.any():
                w[:, mask], v[:, mask], u[:, mask] = path_spline(
                    grid, out[:, mask], scenario.start_velocities[mask],
                    scenario.goal_velocities[mask], scenario.drag, knots)
        meta = PlanMeta(scenario=scenario.to_dict(), planner="detour", margin=0.0,
                        metrics={"converged": True, "runtime_s": time.perf_counter() - start})
        return Plan(grid, w, v, u, np.zeros((self.n_points, m, 2 * d)), meta)
