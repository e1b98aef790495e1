"""Events: a world that changes during an episode (obstacles appear, goals move, drones fail).

Three kinds of event, each a frozen, keyword-only dataclass validated on construction:

- :class:`AddObstacle`: a circle, segment or box appears at ``time``;
- :class:`SetGoal`: drone ``agent``'s goal (and goal velocity, default zero) changes;
- :class:`Disable`: drone ``agent`` stops where it is (velocity zero, no more control)
  and stays in the world as a static obstacle for the others.

An event at time t applies at the first step k of the environment whose time reaches
it, ``k * dt >= t - 1e-9`` (an event at t = 0 applies at reset). The JSON format, one
object per event (a scenario file's ``"events"`` list, or a file of its own read by
:func:`load_events`)::

    [{"time": 2.0, "type": "add_obstacle",
      "obstacle": {"type": "circle", "center": [0, 0], "radius": 0.1}},
     {"time": 3.0, "type": "set_goal", "agent": 1, "goal": [0.4, 0.2],
      "goal_velocity": [0, 0]},
     {"time": 4.0, "type": "disable", "agent": 0}]

:func:`check_events` checks a schedule against a scenario (time in [0, T], agent in
range, shapes, no obstacle on a start or goal at t = 0, goals free of the static
obstacles); :class:`~tsymp_env.scenario.Scenario` calls it for its own ``events``.
:class:`World` is the world as it is at one step, returned by
:meth:`DroneSwarmEnv.world() <tsymp_env.env.DroneSwarmEnv.world>`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from tsymp_env.checks import check_float, check_int
from tsymp_env.geometry import Geometry, clearances_numpy
from tsymp_env.scenario import Box, Circle, Segment, _array, _obstacle_from_dict, read_json

if TYPE_CHECKING:
    from tsymp_env.scenario import Scenario

__all__ = ["EVENT_TYPES", "AddObstacle", "Disable", "Event", "SetGoal", "World",
           "check_events", "event_from_dict", "events_from_list", "load_events",
           "obstacle_dim"]

#: Tolerance of the firing rule k * dt >= t - FIRE_TOLERANCE.
FIRE_TOLERANCE = 1e-9


def _time(value: Any, where: str) -> float:
    return check_float(f"{where}.time", value, minimum=0.0)


@dataclass(frozen=True, kw_only=True, eq=False)
class AddObstacle:
    """An obstacle appears at `time`.

    Args:
        time: When it appears, >= 0.
        obstacle: A `Circle`, `Segment` or `Box` (the scenario's obstacle types).
    """

    time: float
    obstacle: Circle | Segment | Box

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", _time(self.time, "add_obstacle"))
        if not isinstance(self.obstacle, (Circle, Segment, Box)):
            raise TypeError(f"`add_obstacle.obstacle` must be a Circle, Segment or Box, "
                            f"got {self.obstacle!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"time": self.time, "type": "add_obstacle", "obstacle": self.obstacle.to_dict()}


@dataclass(frozen=True, kw_only=True, eq=False)
class SetGoal:
    """Drone `agent`'s goal changes at `time`.

    Args:
        time: When, >= 0.
        agent: Index of the drone, >= 0.
        goal: The new goal position, shape (dim,).
        goal_velocity: The new goal velocity, shape (dim,); None means zero.
    """

    time: float
    agent: int
    goal: np.ndarray
    goal_velocity: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", _time(self.time, "set_goal"))
        object.__setattr__(self, "agent", check_int("set_goal.agent", self.agent, minimum=0))
        goal = _array(self.goal, (None,), "set_goal.goal")
        if goal.shape[0] not in (2, 3):
            raise ValueError(f"`set_goal.goal` must have 2 or 3 components, got "
                             f"{goal.tolist()!r}")
        object.__setattr__(self, "goal", goal)
        velocity = np.zeros(goal.shape) if self.goal_velocity is None else self.goal_velocity
        object.__setattr__(self, "goal_velocity",
                           _array(velocity, goal.shape, "set_goal.goal_velocity"))

    def to_dict(self) -> dict[str, Any]:
        return {"time": self.time, "type": "set_goal", "agent": self.agent,
                "goal": self.goal.tolist(), "goal_velocity": self.goal_velocity.tolist()}


@dataclass(frozen=True, kw_only=True, eq=False)
class Disable:
    """Drone `agent` fails at `time`: it stops and stays as a static obstacle.

    Args:
        time: When, >= 0.
        agent: Index of the drone, >= 0.
    """

    time: float
    agent: int

    def __post_init__(self) -> None:
        object.__setattr__(self, "time", _time(self.time, "disable"))
        object.__setattr__(self, "agent", check_int("disable.agent", self.agent, minimum=0))

    def to_dict(self) -> dict[str, Any]:
        return {"time": self.time, "type": "disable", "agent": self.agent}


Event = AddObstacle | SetGoal | Disable
#: The ``"type"`` of each event in the JSON format.
EVENT_TYPES: dict[str, type] = {"add_obstacle": AddObstacle, "set_goal": SetGoal,
                                "disable": Disable}
_KEYS = {"add_obstacle": ({"time", "obstacle"}, set()),
         "set_goal": ({"time", "agent", "goal"}, {"goal_velocity"}),
         "disable": ({"time", "agent"}, set())}


def event_from_dict(data: Any, *, where: str = "event") -> Event:
    """One event from its JSON object (see the module docstring).

    Args:
        data: The JSON object.
        where: How the message names it, e.g. ``"events[2]"``.

    Raises:
        ValueError: An unknown ``type``, missing or unknown keys, or a bad value.
        TypeError: A value of the wrong type.
    """
    if not isinstance(data, dict) or "type" not in data:
        raise ValueError(f"`{where}` must be an object with a `type`, got {data!r}")
    kind = data["type"]
    if kind not in EVENT_TYPES:
        raise ValueError(f"`{where}.type` must be one of {list(EVENT_TYPES)}, got {kind!r}")
    required, optional = _KEYS[kind]
    keys = set(data) - {"type"}
    if not required <= keys or keys - required - optional:
        raise ValueError(f"`{where}` ({kind}) must have the keys {sorted(required)}"
                         f"{f' (optional {sorted(optional)})' if optional else ''}, got "
                         f"{sorted(keys)}")
    args = {k: v for k, v in data.items() if k != "type"}
    try:
        if kind == "add_obstacle":
            args["obstacle"] = _obstacle_from_dict(data["obstacle"], "obstacle", where)
        return EVENT_TYPES[kind](**args)
    except (TypeError, ValueError) as err:
        raise type(err)(f"`{where}`: {err}") from err


def events_from_list(data: Any, *, source: str = "events") -> tuple[Event, ...]:
    """Events from a JSON list; each error names `source` and the index."""
    if not isinstance(data, list):
        raise ValueError(f"{source}: must be a JSON list of events, got {type(data).__name__}")
    out = []
    for i, e in enumerate(data):
        if not isinstance(e, (AddObstacle, SetGoal, Disable, dict)):
            raise TypeError(f"`events[{i}]` must be an AddObstacle, SetGoal, Disable or its "
                            f"JSON object, got {e!r}")
        out.append(e if not isinstance(e, dict) else event_from_dict(e, where=f"events[{i}]"))
    return tuple(out)


def load_events(path: str | os.PathLike[str]) -> tuple[Event, ...]:
    """Reads a JSON list of events (the format of the module docstring).

    Raises:
        FileNotFoundError: If `path` does not exist.
        ValueError: If the file is not valid JSON or holds a bad event (the message
            names the file and the event's index).
    """
    path = os.fspath(path)
    data = read_json(path)
    try:
        return events_from_list(data, source=path)
    except (TypeError, ValueError) as err:
        raise type(err)(f"{path}: {err}") from err


def obstacle_dim(obstacle: Circle | Segment | Box) -> int:
    """The dimension of an obstacle."""
    if isinstance(obstacle, Circle):
        return obstacle.center.shape[0]
    return (obstacle.start if isinstance(obstacle, Segment) else obstacle.low).shape[0]


def check_events(events: Any, scenario: Scenario) -> tuple[Event, ...]:
    """Validates a schedule against `scenario` and returns it ordered by time (stable).

    Args:
        events: A sequence of events (or of their JSON objects).
        scenario: The scenario they happen in (its own ``events`` are not consulted).

    Raises:
        TypeError: An entry that is neither an event nor an event object.
        ValueError: A time outside [0, T], an agent out of range, a wrong shape, an
            obstacle on a start or goal at t = 0, a goal inside a static obstacle or
            wall, or a drone disabled twice; the message names the event's index.
    """
    if isinstance(events, (str, bytes, dict)) or not hasattr(events, "__iter__"):
        raise TypeError(f"`events` must be a sequence of events, got {events!r}")
    events = tuple(events)
    out = []
    disabled: dict[int, int] = {}
    T, m = scenario.horizon, scenario.n_agents
    for i, e in enumerate(events):
        where = f"events[{i}]"
        if isinstance(e, dict):
            e = event_from_dict(e, where=where)
        if not isinstance(e, (AddObstacle, SetGoal, Disable)):
            raise TypeError(f"`{where}` must be an AddObstacle, SetGoal or Disable, got {e!r}")
        kind = type(e).__name__
        if e.time > T + FIRE_TOLERANCE:
            raise ValueError(f"`{where}.time` ({kind}) must lie in [0, T] = [0, {T:g}], "
                             f"got {e.time!r}")
        if isinstance(e, (SetGoal, Disable)) and e.agent >= m:
            raise ValueError(f"`{where}.agent` ({kind}) must be a drone index in [0, {m - 1}], "
                             f"got {e.agent!r}")
        if isinstance(e, AddObstacle):
            _check_obstacle(e, where, scenario)
        elif isinstance(e, SetGoal):
            _check_goal(e, where, scenario)
        else:
            if e.agent in disabled:
                raise ValueError(f"`{where}` disables drone {e.agent} again (already "
                                 f"disabled by events[{disabled[e.agent]}]); allowed is one "
                                 f"disable event per drone")
            disabled[e.agent] = i
        out.append(e)
    return tuple(sorted(out, key=lambda e: e.time))


def _check_obstacle(e: AddObstacle, where: str, scenario: Scenario) -> None:
    size = obstacle_dim(e.obstacle)
    if size != scenario.dim:
        raise ValueError(f"`{where}.obstacle` must be {scenario.dim}-D like the scenario, "
                         f"got {size}-D: {e.obstacle.to_dict()!r}")
    if e.time > FIRE_TOLERANCE:
        return
    geometry = Geometry.from_obstacles([e.obstacle], None, scenario.dim)
    for key in ("starts", "goals"):
        points = getattr(scenario, key)
        c = clearances_numpy(points, geometry, scenario.radius)["obstacles"][:, 0]
        if np.min(c) < 0:
            j = int(np.argmin(c))
            raise ValueError(f"`{where}.obstacle` appears at t = 0 on top of drone {j}: it "
                             f"overlaps `{key}[{j}]` = {points[j].tolist()} (clearance "
                             f"{c[j]:.4g}); allowed are obstacles clear of every start and "
                             f"goal at t = 0, or a later time")


def _check_goal(e: SetGoal, where: str, scenario: Scenario) -> None:
    if e.goal.shape[0] != scenario.dim:
        raise ValueError(f"`{where}.goal` must have shape ({scenario.dim},), got "
                         f"{e.goal.tolist()!r}")
    c = clearances_numpy(e.goal[None], scenario.geometry(), scenario.radius)
    for kind in ("obstacles", "walls"):
        if c[kind].size and c[kind].min() < 0:
            what = "a static obstacle" if kind == "obstacles" else "a wall of `room`"
            raise ValueError(f"`{where}.goal` = {e.goal.tolist()} of drone {e.agent} overlaps "
                             f"{what} (clearance {c[kind].min():.4g}); allowed are goals "
                             f"free of the scenario's obstacles and walls")


class World(NamedTuple):
    """The world as it is at one step of an episode (returned by ``env.world()``).

    Attributes:
        time: t = step * dt.
        step: Steps taken.
        version: Number of events fired so far this episode (0 after reset unless
            events at t = 0); it changes exactly when an event fires.
        positions: True positions, float64 (M, dim).
        velocities: True velocities, float64 (M, dim).
        goals: Current goals, float64 (M, dim).
        goal_velocities: Current goal velocities, float64 (M, dim).
        live: Drones still flying (neither disabled nor terminated), bool (M,).
        disabled: Disabled drones, bool (M,).
        obstacles: The obstacles present now (the scenario's, then the appeared ones).
        scenario: The episode's scenario as given (its own events included).
        events: The episode's whole schedule (the scenario's events, the option's and
            the random ones drawn at reset), ordered by time.
    """

    time: float
    step: int
    version: int
    positions: np.ndarray
    velocities: np.ndarray
    goals: np.ndarray
    goal_velocities: np.ndarray
    live: np.ndarray
    disabled: np.ndarray
    obstacles: tuple
    scenario: Any
    events: tuple = ()

    @property
    def live_agents(self) -> np.ndarray:
        """Indices of the live drones (the rows of :meth:`from_now`), int (n_live,)."""
        return np.flatnonzero(self.live)

    def from_now(self, name: str | None = None) -> Scenario:
        """The planning problem from this state, over the remaining horizon.

        The live drones only (original order), starting at their current positions and
        velocities, heading for their current goals, within the obstacles present now
        plus one ``Circle(center=position, radius=scenario.radius)`` per disabled drone.

        Args:
            name: The new scenario's name (default ``"<name>_t<time>"``).

        Raises:
            ValueError: When no time remains, no drone is live, or the state overlaps
                (the scenario's own checks).
        """
        s = self.scenario
        remaining = s.horizon - self.time
        if remaining <= 1e-9 * s.horizon:
            raise ValueError(f"no time remains to plan from: t = {self.time:g} >= T = "
                             f"{s.horizon:g}; allowed are states with t < T")
        live = self.live_agents
        if not live.size:
            raise ValueError(f"no live drone to plan for at t = {self.time:g} (every drone "
                             f"is disabled or has left)")
        wrecks = tuple(Circle(center=self.positions[i], radius=s.radius)
                       for i in np.flatnonzero(self.disabled))
        return s.replace(name=name or f"{s.name}_t{self.time:g}", horizon=remaining,
                         starts=self.positions[live], goals=self.goals[live],
                         start_velocities=self.velocities[live],
                         goal_velocities=self.goal_velocities[live],
                         obstacles=tuple(self.obstacles) + wrecks, events=())
