"""A plan resampled on an environment's step grid, and the plan/environment match check.

A :class:`~planners.plan.Plan` lives on its own time grid; an environment steps
with a zero-order hold of length ``dt``. :func:`resample_plan` turns a plan into
a :class:`PlanReference`: the planned state at every step time and one control
to hold over every step.

Control sampling (``sampling``), measured in ``docs/policies.md``:

- ``"midpoint"`` (default): u(t_k + dt/2), the plan's control at the step's middle
  (linear interpolation on the plan grid). Second order in dt for a smooth plan
  (TSympOCNet's u = B^T p), and exact for a plan whose control is itself held
  piecewise constant on a grid the environment's steps subdivide (the IPOPT
  baseline's), because the middle of a step never sits on a jump.
- ``"average"``: the mean of the plan's control over the step,
  (1/dt) int_{t_k}^{t_k + dt} u(s) ds, integrated exactly for the piecewise-linear
  control of the plan grid. Second order for a smooth plan (and exact velocities
  without drag), but it smears the jumps of a piecewise-constant plan over the
  plan-grid interval around them (measured: 4e-3 terminal error on an IPOPT
  room_swap plan, against 6e-7 for the midpoint).
- ``"start"``: u(t_k), the value at the step's start; first order for a smooth plan
  (the velocity error accumulates over the steps).

The planned state between plan grid points is a cubic Hermite interpolant
(positions with the planned velocities as slopes, velocities with the planned
accelerations u - k v|v| as slopes), so it stays fourth-order accurate when the
environment's grid is not the plan's.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from planners.plan import Plan
from tsymp_env.checks import check_choice, check_float, check_int
from tsymp_env.scenario import Scenario

__all__ = ["SAMPLINGS", "PlanReference", "check_plan_matches", "path_spline", "resample_plan",
           "spline_plan"]

SAMPLINGS = ("midpoint", "average", "start")


class PlanReference(NamedTuple):
    """A plan on an environment's step grid t_k = t0 + k dt, k = 0..n_steps.

    Attributes:
        times: Step times, shape (n_steps + 1,).
        positions: Planned positions at the step times, shape (n_steps + 1, n_agents, dim).
        velocities: Planned velocities at the step times, shape (n_steps + 1, n_agents, dim).
        controls: Control held over each step, shape (n_steps, n_agents, dim).
    """

    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    controls: np.ndarray

    @property
    def n_steps(self) -> int:
        return int(self.controls.shape[0])


def _integrated_control(times: np.ndarray, controls: np.ndarray, t: np.ndarray) -> np.ndarray:
    """U(t) = int_{times[0]}^t u for the piecewise-linear u through (times, controls)."""
    h = np.diff(times)
    du = np.diff(controls, axis=0)
    cumulative = np.concatenate(
        [np.zeros((1, *controls.shape[1:])),
         np.cumsum(0.5 * h[:, None, None] * (controls[1:] + controls[:-1]), axis=0)])
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    s = np.clip(t, times[0], times[-1]) - times[i]
    s = s[:, None, None]
    return cumulative[i] + controls[i] * s + du[i] * s**2 / (2 * h[i][:, None, None])


def _linear(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    flat = values.reshape(len(times), -1)
    out = np.stack([np.interp(t, times, flat[:, j]) for j in range(flat.shape[1])], axis=-1)
    return out.reshape(len(t), *values.shape[1:])


def resample_plan(plan: Plan, dt: float, n_steps: int, *, t0: float = 0.0,
                  sampling: str = "midpoint") -> PlanReference:
    """Samples `plan` on the grid t0 + k dt (k = 0..n_steps).

    Args:
        plan: The plan; its times are absolute (they may start at t0 > 0).
        dt: Environment step length > 0.
        n_steps: Number of steps; the grid must end within the plan's time span.
        t0: Time of the first step.
        sampling: How the held control is taken from the plan, one of `SAMPLINGS`.

    Raises:
        ValueError: On an unknown `sampling`, a non-positive `dt`, or a grid that
            leaves the plan's time span.
    """
    check_choice("sampling", sampling, SAMPLINGS)
    dt = check_float("dt", dt, minimum=0, exclusive=True)
    n_steps = check_int("n_steps", n_steps, minimum=1)
    times = np.asarray(plan.times, np.float64)
    grid = t0 + dt * np.arange(n_steps + 1)
    tol = 1e-6 * max(1.0, abs(times[-1]))
    if grid[0] < times[0] - tol or grid[-1] > times[-1] + tol:
        raise ValueError(f"the step grid [{grid[0]:.6g}, {grid[-1]:.6g}] (dt = {dt:.6g}, "
                         f"{n_steps} steps) leaves the plan's time span "
                         f"[{times[0]:.6g}, {times[-1]:.6g}]")
    grid = np.clip(grid, times[0], times[-1])
    w, v, u = (np.asarray(a, np.float64) for a in (plan.positions, plan.velocities, plan.controls))
    drag = float(plan.meta.scenario.get("drag", 0.0))
    positions = CubicHermiteSpline(times, w, v, axis=0)(grid)
    velocities = CubicHermiteSpline(times, v, u - drag * v * np.abs(v), axis=0)(grid)
    if sampling == "average":
        integral = _integrated_control(times, u, grid)
        controls = np.diff(integral, axis=0) / np.diff(grid)[:, None, None]
    elif sampling == "midpoint":
        controls = _linear(times, u, 0.5 * (grid[1:] + grid[:-1]))
    else:
        controls = _linear(times, u, grid[:-1])
    return PlanReference(times=t0 + dt * np.arange(n_steps + 1), positions=positions,
                         velocities=velocities, controls=controls)


def path_spline(times: np.ndarray, positions: np.ndarray, start_velocities: np.ndarray,
                goal_velocities: np.ndarray, drag: float,
                knot_stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The dynamically consistent path through planned positions, on the plan's grid.

    A cubic spline through every `knot_stride`-th position (and the last), clamped to the
    boundary velocities, gives positions, velocities (its rate) and the controls that fly
    it (u = w'' + k v|v|). A plan whose velocities are not the rate of its positions (a
    network short of convergence: the plan's ``kinematic_error``) is tracked as two
    references that disagree; this path is one, through the positions that were checked.
    Where the positions leave the start with another velocity than the drone's, the
    clamped spline turns it over one knot interval.

    Returns:
        (positions, velocities, controls), each of the shape of `positions` (K, M, dim).
    """
    k = len(times)
    knots = np.unique(np.r_[np.arange(0, k, check_int("knot_stride", knot_stride, minimum=1)),
                            k - 1])
    spline = CubicSpline(times[knots], positions[knots], axis=0,
                         bc_type=((1, start_velocities), (1, goal_velocities)))
    velocities = spline(times, 1)
    return spline(times), velocities, spline(times, 2) + drag * velocities * np.abs(velocities)


def spline_plan(plan: Plan, knot_stride: int = 1) -> Plan:
    """`plan` with its velocities and controls those of :func:`path_spline` through its
    positions (costates and meta kept: its metrics and verdict are the original plan's)."""
    s = plan.scenario
    positions, velocities, controls = path_spline(
        np.asarray(plan.times, np.float64), np.asarray(plan.positions, np.float64),
        s.start_velocities, s.goal_velocities, s.drag, knot_stride)
    return plan._replace(positions=positions, velocities=velocities, controls=controls)


def _close(a: np.ndarray | float, b: np.ndarray | float, tol: float = 1e-9) -> bool:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= tol * (1 + np.abs(b))))


def check_plan_matches(plan_scenario: Scenario, env_scenario: Scenario,
                       *, margin: float = 0.0) -> None:
    """Refuses a plan made for another problem than the environment's.

    Compares agent count, dimension, horizon, starts, goals, drag, walls, obstacles
    and the drone radius (the plan's radius may be the true one or the true one
    inflated by the plan's safety `margin`).

    Raises:
        ValueError: Naming the first field that differs, with both values.
    """
    p, e = plan_scenario, env_scenario

    def fail(what: str, plan_value: object, env_value: object) -> ValueError:
        return ValueError(f"plan does not match the environment: {what} is {plan_value} in the "
                          f"plan (scenario {p.name!r}) but {env_value} in the environment "
                          f"(scenario {e.name!r}); plan this scenario first")

    if p.n_agents != e.n_agents:
        raise fail("the number of agents", p.n_agents, e.n_agents)
    if p.dim != e.dim:
        raise fail("the dimension", p.dim, e.dim)
    if not _close(p.horizon, e.horizon):
        raise fail("the horizon T", p.horizon, e.horizon)
    if not (_close(p.radius, e.radius) or _close(p.radius, e.radius + margin)):
        raise fail("the drone radius", p.radius, e.radius)
    if not _close(p.drag, e.drag):
        raise fail("the drag k", p.drag, e.drag)
    if (p.room is None) != (e.room is None) or (p.room is not None and not _close(p.room, e.room)):
        raise fail("the room (walls)", None if p.room is None else p.room.tolist(),
                   None if e.room is None else e.room.tolist())
    po, eo = [o.to_dict() for o in p.obstacles], [o.to_dict() for o in e.obstacles]
    if len(po) != len(eo) or any(
            a["type"] != b["type"] or any(not _close(a[k], b[k]) for k in a if k != "type")
            for a, b in zip(po, eo)):
        raise fail("the obstacle geometry", f"{len(po)} obstacle(s)", f"{len(eo)} obstacle(s) "
                   f"{'(different)' if len(po) == len(eo) else ''}".strip())
    for key in ("starts", "goals"):
        if not _close(getattr(p, key), getattr(e, key), 1e-6):
            worst = int(np.argmax(np.abs(getattr(p, key) - getattr(e, key)).max(axis=-1)))
            raise fail(f"`{key}[{worst}]`", getattr(p, key)[worst].tolist(),
                       getattr(e, key)[worst].tolist())
