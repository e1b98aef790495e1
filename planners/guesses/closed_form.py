"""Plans known in closed form, for tests and benchmarks of the policies.

``cubic_plan``: the cubic Hermite path from (w0, v0) to (wT, vT) in time T. It is
dynamically exact for any drag (u = w'' + k v|v|), and without drag it is the
minimum-energy solution of the unconstrained problem, with the costates of that
LQ problem (p_v = u, p_w = -u', a constant). It ignores every obstacle and pair.

``held_control_plan``: a drag-free plan whose control is held constant on each of
``n_intervals`` (as the IPOPT baseline's zero-order hold), exact on a fine grid.
"""

from __future__ import annotations

import numpy as np

from planners.guesses.paths import hermite_paths
from planners.plan import Plan, PlanMeta
from tsymp_env.scenario import Scenario

__all__ = ["cubic_plan", "held_control_plan"]


def cubic_plan(scenario: Scenario, n_points: int = 2001, *, margin: float = 0.0) -> Plan:
    """The cubic Hermite plan of `scenario` on `n_points` uniform times."""
    T = scenario.horizon
    t = np.linspace(0.0, T, n_points)
    ends = (scenario.starts, scenario.goals, scenario.start_velocities, scenario.goal_velocities)
    w, v, acc, jerk = hermite_paths(*ends, T, t / T, derivatives=3)
    u = acc + scenario.drag * v * np.abs(v)
    p_w = -jerk
    meta = PlanMeta(scenario=scenario.to_dict(), planner="cubic", config={}, metrics={},
                    margin=margin)
    return Plan(times=t, positions=w, velocities=v, controls=u,
                costates=np.concatenate([p_w, u], axis=-1), meta=meta)


def held_control_plan(scenario: Scenario, n_intervals: int, per_interval: int = 10) -> Plan:
    """Drag-free plan with u held on each interval at the cubic's mid-interval control.

    Args:
        scenario: A scenario with drag 0 (the held-control path is exact only then).
        n_intervals: Number of intervals of constant control.
        per_interval: Grid points per interval of the returned plan.
    """
    if scenario.drag != 0:
        raise ValueError(f"`held_control_plan` is exact only without drag, got "
                         f"drag={scenario.drag!r}")
    smooth = cubic_plan(scenario, 2 * n_intervals + 1)
    held = smooth.controls[1::2]  # the cubic's control at each interval's middle
    h = scenario.horizon / n_intervals
    s = np.linspace(0.0, h, per_interval + 1)[:-1, None, None]
    w, v, ws, vs, us = scenario.starts, scenario.start_velocities, [], [], []
    for u in held:
        ws.append(w + v * s + 0.5 * u * s**2)
        vs.append(v + u * s)
        us.append(np.broadcast_to(u, ws[-1].shape))
        w, v = w + v * h + 0.5 * u * h**2, v + u * h
    ws, vs, us = (np.concatenate(a + [b[None]]) for a, b in ((ws, w), (vs, v), (us, held[-1])))
    times = np.linspace(0.0, scenario.horizon, len(ws))
    return Plan(times, ws, vs, us, np.concatenate([us, us], -1), smooth.meta)
