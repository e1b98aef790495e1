"""`EpisodeEvents`: the Python side of one episode's event schedule (for the shells).

The pure core sees a schedule as arrays (:class:`~tsymp_env.schedule.EventArrays`); the
PettingZoo env and its Gymnasium view also need it as events: the whole schedule for
``world().events``, which events fire at a step (the ``"events"`` of the infos), which
obstacles are present (``world().obstacles``) and which user-given obstacle was dropped
because it would have appeared on a drone (refused with a ``ValueError``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tsymp_env.events import AddObstacle, Disable, SetGoal
from tsymp_env.geometry import Geometry, clearances_numpy
from tsymp_env.scenario import Circle
from tsymp_env.schedule import NEVER, events_from_arrays, fire_step, obstacle_events

__all__ = ["EpisodeEvents"]


class EpisodeEvents:
    """One episode's schedule: the fixed events plus the random ones drawn at reset.

    Args:
        fixed: The env's fixed schedule (scenario and option events), ordered by time.
        arrays: The episode's `EventArrays` (after the random draw, if any).
        fixed_arrays: The fixed schedule's `EventArrays` (before the draw).
        dt: Step length.
        drawn: Whether `arrays` holds random events.
    """

    def __init__(self, fixed: tuple, arrays: Any, fixed_arrays: Any, dt: float,
                 drawn: bool) -> None:
        self.dt = dt
        random: tuple = ()
        if drawn:
            n_c = sum(isinstance(e, AddObstacle) and isinstance(e.obstacle, Circle)
                      for e in fixed)
            n_g = len(fixed) - sum(isinstance(e, (AddObstacle, Disable)) for e in fixed)
            random = events_from_arrays(arrays, dt, n_c, n_g)
            steps = np.asarray(arrays.disable_steps)
            before = np.asarray(fixed_arrays.disable_steps)
            random += tuple(Disable(time=float(steps[i]) * dt, agent=int(i))
                            for i in np.flatnonzero(steps < before))
        #: Every event of the episode, ordered by time.
        self.events: tuple = tuple(sorted(fixed + random, key=lambda e: e.time))
        user = obstacle_events(fixed)
        circles = [e for e in user if isinstance(e.obstacle, Circle)]
        rows = iter(e for e in random if isinstance(e, AddObstacle))
        c_steps = np.asarray(arrays.circle_steps)
        # One entry per obstacle column of the arrays: (event or None, given by the user).
        self.columns: list[tuple[AddObstacle | None, bool]] = [(e, True) for e in circles]
        self.columns += [(next(rows) if c_steps[k] < NEVER else None, False)
                         for k in range(len(circles), c_steps.shape[0])]
        self.columns += [(e, True) for e in user[len(circles):]]
        self._fires: dict[int, list] = {}
        for index, e in enumerate(self.events):
            column = next((k for k, (c, _) in enumerate(self.columns) if c is e), None)
            self._fires.setdefault(fire_step(e.time, dt), []).append((index, e, column))

    def fired(self, step: int, column_steps: Any) -> tuple[list[dict], tuple | None]:
        """(the events fired at `step` as dicts, the first refused (index, event) or None).

        Args:
            step: The step.
            column_steps: A callable returning the obstacle columns' steps now (called
                only when an obstacle fires at `step`); `NEVER` marks a dropped one.
        """
        out, refused = [], None
        for index, e, column in self._fires.get(step, ()):
            if column is not None and column_steps()[column] >= NEVER:
                if self.columns[column][1] and refused is None:
                    refused = (index, e)
                continue
            out.append(e.to_dict())
        return out, refused

    def goals(self, goals: np.ndarray, goal_velocities: np.ndarray,
              step: int) -> tuple[np.ndarray, np.ndarray]:
        """The goals and goal velocities current at `step`, float64 (M, dim) (exact)."""
        goals, goal_velocities = np.array(goals, np.float64), np.array(goal_velocities,
                                                                        np.float64)
        for e in self.events:  # ordered by time, as the core orders them
            if isinstance(e, SetGoal) and fire_step(e.time, self.dt) <= step:
                goals[e.agent], goal_velocities[e.agent] = e.goal, e.goal_velocity
        return goals, goal_velocities

    def appeared(self, column_steps: np.ndarray, step: int) -> tuple:
        """The event obstacles present at `step`."""
        return tuple(c.obstacle for (c, _), k in zip(self.columns, column_steps)
                     if c is not None and k <= step)


def refusal(index: int, event: AddObstacle, positions: np.ndarray, present: np.ndarray,
            radius: float, time: float) -> ValueError:
    """The error of a user-given obstacle that would appear on a present drone."""
    geometry = Geometry.from_obstacles([event.obstacle], None, positions.shape[1])
    c = clearances_numpy(positions, geometry, radius)["obstacles"][:, 0]
    c = np.where(present, c, np.inf)
    j = int(np.argmin(c))
    return ValueError(f"events[{index}] ({event.obstacle.to_dict()['type']} obstacle at t = "
                      f"{event.time:g}) would appear on top of drone_{j} at t = {time:g} "
                      f"(clearance {c[j]:.4g}); allowed are obstacles that appear clear of "
                      f"every drone: move it or give it another time")
