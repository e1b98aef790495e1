"""The scenario model shared by the environment and the planners.

A :class:`Scenario` is static configuration: a frozen, keyword-only dataclass
validated in ``__post_init__``. Arrays are stored as read-only float64 numpy
arrays. :meth:`Scenario.geometry` turns the obstacles into the traced
:class:`~tsymp_env.geometry.Geometry` pytree that the pure clearance functions
take, so the environment and the planners check exactly the same constraints.

The JSON file format (``Scenario.to_dict`` / ``Scenario.from_dict``)::

    {"name": "my_scene", "dim": 2, "horizon": 10.0, "drag": 0.0, "radius": 0.02,
     "room": [[-0.545, 0.545], [-0.545, 0.545]],
     "starts": [[-0.5, 0.5], [0.5, 0.5]], "goals": [[0.5, -0.5], [-0.5, -0.5]],
     "start_velocities": [[0, 0], [0, 0]], "goal_velocities": [[0, 0], [0, 0]],
     "obstacles": [{"type": "circle", "center": [0, 0], "radius": 0.15},
                   {"type": "segment", "start": [0.1, 0.2], "end": [0.2, 0.3],
                    "half_width": 0.015},
                   {"type": "box", "low": [-0.1, -0.1], "high": [0.1, 0.1]}],
     "velocity_cost": 0.0, "max_acceleration": 1.0}

Optional keys: ``start_velocities``, ``goal_velocities`` (default zero),
``obstacles`` (default none), ``room`` (default none), ``drag`` (0),
``velocity_cost`` (0), ``max_acceleration`` (1), ``events`` (default none: a list of
events in the format of :mod:`tsymp_env.events`, written only when there are some).
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tsymp_env.atomic_io import write_json
from tsymp_env.checks import check_float
from tsymp_env.geometry import Geometry, clearances_numpy

__all__ = ["Box", "Circle", "Scenario", "Segment", "load_scenario", "save_scenario"]


def _array(value: Any, shape: tuple[int | None, ...], key: str) -> np.ndarray:
    """Converts `value` to a read-only float64 array of `shape` (None = any), or raises."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"`{key}` must be numeric with shape {_fmt(shape)}, "
                         f"got {value!r}") from err
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise ValueError(f"`{key}` must have shape {_fmt(shape)}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"`{key}` must be finite, got {arr.tolist()!r}")
    arr.setflags(write=False)
    return arr


def _fmt(shape: tuple[int | None, ...]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


@dataclass(frozen=True, kw_only=True, eq=False)
class Circle:
    """A circle (2-D) or sphere (3-D) obstacle.

    Args:
        center: Centre, shape (dim,).
        radius: Radius C_o > 0.
    """

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _array(self.center, (None,), "circle.center"))
        object.__setattr__(self, "radius", check_float("circle.radius", self.radius,
                                                       minimum=0.0, exclusive=True))

    def to_dict(self) -> dict[str, Any]:
        return {"type": "circle", "center": self.center.tolist(), "radius": self.radius}


@dataclass(frozen=True, kw_only=True, eq=False)
class Segment:
    """A thick wall segment (a capsule): points within `half_width` of [start, end].

    Args:
        start: First end point, shape (dim,).
        end: Second end point, shape (dim,).
        half_width: Half thickness of the wall, >= 0.
    """

    start: np.ndarray
    end: np.ndarray
    half_width: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _array(self.start, (None,), "segment.start"))
        object.__setattr__(self, "end", _array(self.end, self.start.shape, "segment.end"))
        object.__setattr__(self, "half_width",
                           check_float("segment.half_width", self.half_width, minimum=0.0))

    def to_dict(self) -> dict[str, Any]:
        return {"type": "segment", "start": self.start.tolist(), "end": self.end.tolist(),
                "half_width": self.half_width}


@dataclass(frozen=True, kw_only=True, eq=False)
class Box:
    """An axis-aligned box obstacle between corners `low` and `high`.

    Args:
        low: Lower corner, shape (dim,).
        high: Upper corner, shape (dim,), each entry > the matching `low` entry.
    """

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "low", _array(self.low, (None,), "box.low"))
        object.__setattr__(self, "high", _array(self.high, self.low.shape, "box.high"))
        if np.any(self.high <= self.low):
            raise ValueError(f"`box.high` must exceed `box.low` on every axis, got "
                             f"low={self.low.tolist()}, high={self.high.tolist()}")

    def to_dict(self) -> dict[str, Any]:
        return {"type": "box", "low": self.low.tolist(), "high": self.high.tolist()}


Obstacle = Circle | Segment | Box
_OBSTACLE_TYPES: dict[str, type] = {"circle": Circle, "segment": Segment, "box": Box}

_REQUIRED_KEYS = ("name", "dim", "horizon", "radius", "starts", "goals")
_OPTIONAL_KEYS = ("drag", "room", "start_velocities", "goal_velocities", "obstacles",
                  "velocity_cost", "max_acceleration", "events")


@dataclass(frozen=True, kw_only=True, eq=False)
class Scenario:
    """A multi-drone path-planning scenario.

    Args:
        name: Identifier used in file names and tables.
        dim: Spatial dimension, 2 or 3.
        horizon: Final time T > 0.
        drag: Quadratic drag coefficient k >= 0 in v' = u - k v|v|.
        radius: Drone radius C_d > 0.
        room: Per-axis wall bounds, shape (dim, 2), or None for no walls. A drone's
            centre must stay `radius` inside them.
        starts: Start positions, shape (n_agents, dim).
        goals: Goal positions, shape (n_agents, dim).
        start_velocities: Start velocities, shape (n_agents, dim); None means zero.
        goal_velocities: Goal velocities, shape (n_agents, dim); None means zero.
        obstacles: Circles/spheres, segments and boxes.
        velocity_cost: Weight c of 1/2 c|v|^2 in the running cost, >= 0.
        max_acceleration: Bound on each component of the control u, > 0.
        events: Events of an episode (:mod:`tsymp_env.events`: obstacles that appear,
            goal changes, drone failures), checked against the scenario and stored
            ordered by time.

    Raises:
        ValueError: On a wrong shape, a non-positive radius or horizon, a start or
            goal that overlaps another drone, an obstacle or a wall, or a bad event.
    """

    name: str
    dim: int
    horizon: float
    drag: float = 0.0
    radius: float
    room: np.ndarray | None = None
    starts: np.ndarray
    goals: np.ndarray
    start_velocities: np.ndarray | None = None
    goal_velocities: np.ndarray | None = None
    obstacles: tuple[Obstacle, ...] = field(default=())
    velocity_cost: float = 0.0
    max_acceleration: float = 1.0
    events: tuple[Any, ...] = field(default=())

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"`name` must be a non-empty string, got {self.name!r}")
        if self.dim not in (2, 3) or isinstance(self.dim, bool):
            raise ValueError(f"`dim` must be 2 or 3, got {self.dim!r}")
        set_(self, "horizon", check_float("horizon", self.horizon, minimum=0.0, exclusive=True))
        set_(self, "drag", check_float("drag", self.drag, minimum=0.0))
        set_(self, "radius", check_float("radius", self.radius, minimum=0.0, exclusive=True))
        set_(self, "velocity_cost", check_float("velocity_cost", self.velocity_cost, minimum=0.0))
        set_(self, "max_acceleration",
             check_float("max_acceleration", self.max_acceleration, minimum=0.0,
                         exclusive=True))
        starts = _array(self.starts, (None, self.dim), "starts")
        if starts.shape[0] < 1:
            raise ValueError("`starts` must hold at least one drone, got shape (0, dim)")
        set_(self, "starts", starts)
        set_(self, "goals", _array(self.goals, starts.shape, "goals"))
        for key in ("start_velocities", "goal_velocities"):
            value = getattr(self, key)
            set_(self, key, _array(np.zeros(starts.shape) if value is None else value,
                                   starts.shape, key))
        if self.room is not None:
            room = _array(self.room, (self.dim, 2), "room")
            if np.any(room[:, 1] - room[:, 0] <= 2 * self.radius):
                raise ValueError(f"`room` must be wider than a drone (2 * radius = "
                                 f"{2 * self.radius}) on every axis, got {room.tolist()}")
            set_(self, "room", room)
        obstacles = tuple(self.obstacles)
        for i, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, (Circle, Segment, Box)):
                raise TypeError(f"`obstacles[{i}]` must be a Circle, Segment or Box, "
                                f"got {obstacle!r}")
            size = (obstacle.center if isinstance(obstacle, Circle) else
                    obstacle.start if isinstance(obstacle, Segment) else obstacle.low).shape[0]
            if size != self.dim:
                raise ValueError(f"`obstacles[{i}]` ({type(obstacle).__name__.lower()}) must be "
                                 f"{self.dim}-D like the scenario, got {size}-D")
        set_(self, "obstacles", obstacles)
        for key in ("starts", "goals"):
            self._check_free(getattr(self, key), key)
        from tsymp_env.events import check_events  # events build on this module

        set_(self, "events", check_events(self.events, self) if self.events else ())

    def _check_free(self, positions: np.ndarray, key: str) -> None:
        c = clearances_numpy(positions, self.geometry(), self.radius)
        if c["pairs"].size and c["pairs"].min() < 0:
            i, j = np.unravel_index(np.argmin(c["pair_matrix"]), c["pair_matrix"].shape)
            raise ValueError(f"`{key}` overlap: drones {i} and {j} are closer than 2 * radius "
                             f"= {2 * self.radius} (clearance {c['pair_matrix'][i, j]:.4g})")
        for kind in ("obstacles", "walls"):
            if c[kind].size and c[kind].min() < 0:
                i, j = np.unravel_index(np.argmin(c[kind]), c[kind].shape)
                order = [n for kind_ in (Circle, Segment, Box)
                         for n, o in enumerate(self.obstacles) if isinstance(o, kind_)]
                what = f"`obstacles[{order[j]}]`" if kind == "obstacles" else "a wall of `room`"
                raise ValueError(f"`{key}[{i}]` = {positions[i].tolist()} overlaps {what} "
                                 f"(clearance {c[kind][i, j]:.4g})")

    @property
    def n_agents(self) -> int:
        """Number of drones M."""
        return int(self.starts.shape[0])

    @property
    def state_dim(self) -> int:
        """Size n = 2 M dim of the global state x = (positions, velocities)."""
        return 2 * self.n_agents * self.dim

    def geometry(self) -> Geometry:
        """The obstacles and walls as arrays for the pure clearance functions."""
        return Geometry.from_obstacles(self.obstacles, self.room, self.dim)

    def to_dict(self) -> dict[str, Any]:
        """The scenario in the JSON file format (exactly the documented keys)."""
        return {
            "name": self.name, "dim": self.dim, "horizon": self.horizon, "drag": self.drag,
            "radius": self.radius, "room": None if self.room is None else self.room.tolist(),
            "starts": self.starts.tolist(), "goals": self.goals.tolist(),
            "start_velocities": self.start_velocities.tolist(),
            "goal_velocities": self.goal_velocities.tolist(),
            "obstacles": [o.to_dict() for o in self.obstacles],
            "velocity_cost": self.velocity_cost, "max_acceleration": self.max_acceleration,
        } | ({"events": [e.to_dict() for e in self.events]} if self.events else {})

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, source: str = "scenario") -> Scenario:
        """Builds a scenario from the JSON file format, naming the bad key on error."""
        if not isinstance(data, dict):
            raise ValueError(f"{source}: must be a JSON object, got {type(data).__name__}")
        missing = [k for k in _REQUIRED_KEYS if k not in data]
        if missing:
            raise ValueError(f"{source}: missing required key(s) {missing}")
        unknown = sorted(set(data) - set(_REQUIRED_KEYS) - set(_OPTIONAL_KEYS))
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown}; allowed are "
                             f"{list(_REQUIRED_KEYS + _OPTIONAL_KEYS)}")
        kwargs = {k: v for k, v in data.items() if k not in ("obstacles", "events")}
        if data.get("events"):
            from tsymp_env.events import events_from_list

            try:
                kwargs["events"] = events_from_list(data["events"], source=source)
            except (TypeError, ValueError) as err:
                raise type(err)(f"{source}: {err}") from err
        kwargs["obstacles"] = tuple(
            _obstacle_from_dict(o, f"obstacles[{i}]", source)
            for i, o in enumerate(data.get("obstacles") or []))
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as err:
            raise type(err)(f"{source}: {err}") from err

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _obstacle_from_dict(data: Any, key: str, source: str) -> Obstacle:
    if not isinstance(data, dict) or "type" not in data:
        raise ValueError(f"{source}: `{key}` must be an object with a `type`, got {data!r}")
    kind = data["type"]
    if kind not in _OBSTACLE_TYPES:
        raise ValueError(f"{source}: `{key}.type` must be one of {list(_OBSTACLE_TYPES)}, "
                         f"got {kind!r}")
    cls = _OBSTACLE_TYPES[kind]
    fields_ = {f.name for f in dataclasses.fields(cls)}
    args = {k: v for k, v in data.items() if k != "type"}
    if set(args) != fields_:
        raise ValueError(f"{source}: `{key}` ({kind}) must have exactly the keys "
                         f"{sorted(fields_)}, got {sorted(args)}")
    try:
        return cls(**args)
    except (TypeError, ValueError) as err:
        raise type(err)(f"{source}: `{key}`: {err}") from err


def read_json(path: str) -> Any:
    """The JSON document in `path` (ValueError naming the file if it is not valid JSON)."""
    with open(path, encoding="utf-8") as f:
        try:
            return json.load(f)
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON: {err}") from err


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Reads a scenario JSON file.

    Raises:
        FileNotFoundError: If `path` does not exist.
        ValueError: If the file is not valid JSON or not a valid scenario; the message
            names the file, the key and the problem.
    """
    path = os.fspath(path)
    return Scenario.from_dict(read_json(path), source=path)


def save_scenario(scenario: Scenario, path: str | os.PathLike[str]) -> None:
    """Writes `scenario` as a JSON file (atomically)."""
    write_json(path, scenario.to_dict())
