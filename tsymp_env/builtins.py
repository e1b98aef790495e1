"""The paper's scenarios with the published geometry, and `make_scenario`.

Geometry follows ``ORIGINAL_CODE.md`` section 5. For every 2-D built-in the
room is [-(0.525 + C_d), 0.525 + C_d]^2, so the wall constraint on a drone's
centre sits at +/-0.525 as in the published code.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable
from importlib import resources
from typing import Any

import numpy as np

from tsymp_env.scenario import Box, Circle, Scenario, Segment, load_scenario

__all__ = ["BUILTIN_SCENARIOS", "as_scenario", "make_scenario", "room_swap_rings",
           "square_ring_points"]

_HORIZON = 10.0
_WALL = 0.525  # wall constraint on a drone's centre in the published 2-D code
_CORNERS = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])
# (rings r, points per edge e) of the published room-swap runs, M = 4 r (e - r + 1).
_PUBLISHED_RINGS = {4: (1, 1), 8: (1, 2), 16: (1, 4), 32: (2, 5), 64: (2, 9)}


def _room(radius: float) -> list[list[float]]:
    half = _WALL + radius
    return [[-half, half], [-half, half]]


def _data_rows(name: str) -> list[list[float]]:
    text = resources.files("tsymp_env").joinpath("data", name).read_text(encoding="utf-8")
    rows = list(csv.reader(text.splitlines()))
    return [[float(v) for v in row] for row in rows[1:] if row]


def square_ring_points(rings: int, per_edge: int) -> np.ndarray:
    """Start points on `rings` square rings of the room's perimeter (published generator).

    With g = linspace(-0.5, 0.5, per_edge + 1), ring i takes the left edge
    (g[i], g[i+1 .. e-1-i]) and the top edge (g[i .. e-i], g[e-i]) and their negatives.

    Returns:
        Points, shape (4 r (e - r + 1), 2).
    """
    if rings < 1 or per_edge < 1 or (per_edge < 2 * rings and (rings, per_edge) != (1, 1)):
        raise ValueError(f"square rings need rings >= 1 and per_edge >= 2 * rings (or (1, 1)), "
                         f"got rings={rings}, per_edge={per_edge}")
    e = per_edge
    g = np.linspace(-0.5, 0.5, e + 1)
    half = []
    for i in range(rings):
        half += [(g[i], y) for y in g[i + 1:e - i]]
        half += [(x, g[e - i]) for x in g[i:e - i + 1]]
    half = np.array(half)
    return np.concatenate([half, -half])


def room_swap_rings(n_agents: int) -> tuple[int, int]:
    """(rings, points per edge) for `n_agents` drones: the published choice where there is
    one, else the admissible choice with the widest spacing (fewest points per edge)."""
    if n_agents in _PUBLISHED_RINGS:
        return _PUBLISHED_RINGS[n_agents]
    options = [(r, n_agents // (4 * r) + r - 1) for r in range(1, n_agents // 4 + 1)
               if n_agents % (4 * r) == 0]
    options = [(r, e) for r, e in options if e >= 2 * r]
    if n_agents < 4 or not options:
        allowed = sorted({4 * r * (e - r + 1) for r in range(1, 5) for e in range(2 * r, 20)}
                         | set(_PUBLISHED_RINGS))
        raise ValueError(f"`n_agents` for room_swap must be 4 r (e - r + 1) with e >= 2 r, "
                         f"got {n_agents!r}; for example {allowed[:16]}")
    return min(options, key=lambda re: re[1])


def _single_obstacle(drag: float = 0.0) -> Scenario:
    radius = 0.05
    return Scenario(name="single_obstacle", dim=2, horizon=_HORIZON, drag=drag, radius=radius,
                    room=_room(radius), starts=[[-0.5, 0.5]], goals=[[0.5, -0.5]],
                    obstacles=(Circle(center=[0.0, 0.0], radius=0.15),))


def _four_agents(drag: float = 0.0) -> Scenario:
    radius = 0.05
    return Scenario(name="four_agents", dim=2, horizon=_HORIZON, drag=drag, radius=radius,
                    room=_room(radius), starts=_CORNERS, goals=-_CORNERS,
                    obstacles=(Circle(center=[0.0, 0.0], radius=0.15),), velocity_cost=1.0)


def _room_swap(n_agents: int = 8, drag: float = 0.0) -> Scenario:
    rings, per_edge = room_swap_rings(n_agents)
    starts = square_ring_points(rings, per_edge)
    radius = 0.02
    return Scenario(name=f"room_swap_{n_agents}", dim=2, horizon=_HORIZON, drag=drag,
                    radius=radius, room=_room(radius), starts=starts, goals=-starts)


def _maze(drag: float = 0.0) -> Scenario:
    radius = 0.02
    segments = tuple(Segment(start=row[:2], end=row[2:], half_width=0.015)
                     for row in _data_rows("maze_segments.csv"))
    return Scenario(name="maze", dim=2, horizon=_HORIZON, drag=drag, radius=radius,
                    room=_room(radius), starts=_CORNERS, goals=-_CORNERS, obstacles=segments)


def _swarm3d(drag: float = 0.0) -> Scenario:
    rows = np.array(_data_rows("swarm3d_endpoints.csv"))
    boxes = (Box(low=[-1.8, -0.3, 0.2], high=[1.8, 0.3, 6.8]),
             Box(low=[2.2, -0.8, 0.2], high=[3.8, 0.8, 3.8]))
    return Scenario(name="swarm3d", dim=3, horizon=_HORIZON, drag=drag, radius=0.2, room=None,
                    starts=rows[:, :3], goals=rows[:, 3:], obstacles=boxes,
                    max_acceleration=2.0)


_BUILDERS: dict[str, Callable[..., Scenario]] = {
    "single_obstacle": _single_obstacle,
    "four_agents": _four_agents,
    "room_swap": _room_swap,
    "maze": _maze,
    "swarm3d": _swarm3d,
}

#: Built-in scenario names with a one-line description each.
BUILTIN_SCENARIOS: dict[str, str] = {
    "single_obstacle": "1 drone, corner to corner around a circle (C_o 0.15, C_d 0.05); "
                       "drag k selectable (0, 1, 2 published)",
    "four_agents": "4 drones, corners to opposite corners around a circle; cost "
                   "1/2(|u|^2 + |v|^2)",
    "room_swap": "M drones on square rings of the room swap to the opposite point "
                 "(M = 4, 8, 16, 32, 64 published; C_d 0.02)",
    "maze": "4 drones, corners to opposite corners through 26 wall segments (C_d 0.02)",
    "swarm3d": "100 drones in 3-D past two boxes, no walls (C_d 0.2)",
}

_SCENARIO_OPTIONS = ("drag", "radius", "horizon", "velocity_cost", "max_acceleration", "name")


def make_scenario(name_or_path: str | os.PathLike[str] | Scenario, **options: Any) -> Scenario:
    """Returns a built-in scenario by name, or loads a scenario JSON file.

    Args:
        name_or_path: A name from `BUILTIN_SCENARIOS`, a path to a scenario JSON
            file, or a `Scenario` (returned with `options` applied).
        **options: ``n_agents`` (room_swap only; other scenarios accept only their own
            count) and overrides of ``drag``, ``radius``, ``horizon``,
            ``velocity_cost``, ``max_acceleration``, ``name``.

    Raises:
        ValueError: On an unknown name or option, or invalid values.
    """
    unknown = sorted(set(options) - {"n_agents", *_SCENARIO_OPTIONS})
    if unknown:
        raise ValueError(f"unknown scenario option(s) {unknown}; allowed are "
                         f"{['n_agents', *_SCENARIO_OPTIONS]}")
    options = {k: v for k, v in options.items() if v is not None}
    n_agents = options.pop("n_agents", None)
    if isinstance(name_or_path, Scenario):
        scenario = name_or_path
    elif str(name_or_path) in _BUILDERS:
        name = str(name_or_path)
        if name == "room_swap":
            scenario = _room_swap(**({} if n_agents is None else {"n_agents": n_agents}))
            n_agents = None
        else:
            scenario = _BUILDERS[name]()
    elif os.path.exists(os.fspath(name_or_path)):
        scenario = load_scenario(name_or_path)
    else:
        raise ValueError(f"scenario must be a built-in name {list(_BUILDERS)} or an existing "
                         f"JSON file, got {str(name_or_path)!r}")
    if n_agents is not None and n_agents != scenario.n_agents:
        raise ValueError(f"`n_agents` can only be changed for room_swap; {scenario.name!r} has "
                         f"{scenario.n_agents} drones, got n_agents={n_agents!r}")
    return scenario.replace(**options) if options else scenario


def as_scenario(scenario: Scenario | str | os.PathLike[str]) -> Scenario:
    """`scenario` itself, or the built-in scenario or JSON file it names.

    Raises:
        TypeError: If `scenario` is neither a `Scenario`, a string nor a path.
        ValueError: If it names neither a built-in scenario nor an existing file.
    """
    if isinstance(scenario, Scenario):
        return scenario
    if not isinstance(scenario, (str, os.PathLike)):
        raise TypeError(f"`scenario` must be a Scenario, a built-in name or a JSON path, "
                        f"got {scenario!r}")
    return make_scenario(scenario)
