"""Scenario model: JSON round trips, every invalid-file branch, the built-ins' geometry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tsymp_env import BUILTIN_SCENARIOS, Box, Circle, Scenario, Segment, make_scenario
from tsymp_env.builtins import room_swap_rings, square_ring_points
from tsymp_env.scenario import load_scenario, save_scenario

# The example of the file format in issue 2, verbatim.
ISSUE_EXAMPLE = {
    "name": "my_scene", "dim": 2, "horizon": 10.0, "drag": 0.0, "radius": 0.02,
    "room": [[-0.545, 0.545], [-0.545, 0.545]],
    "starts": [[-0.5, 0.5], [0.5, 0.5]], "goals": [[0.5, -0.5], [-0.5, -0.5]],
    "start_velocities": [[0, 0], [0, 0]], "goal_velocities": [[0, 0], [0, 0]],
    "obstacles": [{"type": "circle", "center": [0, 0], "radius": 0.15},
                  {"type": "segment", "start": [0.1, 0.2], "end": [0.2, 0.3], "half_width": 0.015},
                  {"type": "box", "low": [-0.1, -0.1], "high": [0.1, 0.1]}],
    "velocity_cost": 0.0, "max_acceleration": 1.0}

MINIMAL = {"name": "tiny", "dim": 2, "horizon": 1.0, "radius": 0.1,
           "starts": [[0.0, 0.0]], "goals": [[1.0, 0.0]]}


def _write(tmp_path, data, name="s.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return path


# ------------------------------------------------------------------ round trips
def test_issue_example_loads_and_round_trips(tmp_path):
    s = load_scenario(_write(tmp_path, ISSUE_EXAMPLE))
    assert (s.n_agents, s.dim, len(s.obstacles)) == (2, 2, 3)
    assert [type(o) for o in s.obstacles] == [Circle, Segment, Box]
    assert s.to_dict() == json.loads(json.dumps(ISSUE_EXAMPLE, default=float)) | {
        "start_velocities": [[0.0, 0.0]] * 2, "goal_velocities": [[0.0, 0.0]] * 2,
        "obstacles": s.to_dict()["obstacles"]}
    assert set(s.to_dict()) == set(ISSUE_EXAMPLE)  # exactly the documented keys


@pytest.mark.parametrize("name", sorted(BUILTIN_SCENARIOS))
def test_builtin_save_load_round_trip(tmp_path, name):
    s = make_scenario(name)
    path = tmp_path / f"{name}.json"
    save_scenario(s, path)
    back = load_scenario(path)
    assert back.to_dict() == s.to_dict()
    assert make_scenario(str(path)).to_dict() == s.to_dict()  # paths go through make_scenario


def test_optional_keys_default(tmp_path):
    s = load_scenario(_write(tmp_path, MINIMAL))
    assert s.drag == 0.0 and s.velocity_cost == 0.0 and s.max_acceleration == 1.0
    assert s.room is None and s.obstacles == ()
    np.testing.assert_array_equal(s.start_velocities, np.zeros((1, 2)))
    np.testing.assert_array_equal(s.goal_velocities, np.zeros((1, 2)))
    assert not s.starts.flags.writeable  # frozen data


# ------------------------------------------------------------- invalid files
def _bad(**changes):
    data = json.loads(json.dumps(ISSUE_EXAMPLE))
    for k, v in changes.items():
        if v is KeyError:
            del data[k]
        else:
            data[k] = v
    return data


BAD_FILES = [
    ("not json {", ValueError, r"not valid JSON"),
    ([1, 2], ValueError, r"must be a JSON object, got list"),
    (_bad(starts=KeyError), ValueError, r"missing required key\(s\) \['starts'\]"),
    (_bad(colour="red"), ValueError, r"unknown key\(s\) \['colour'\]"),
    (_bad(obstacles=[{"center": [0, 0], "radius": 0.1}]), ValueError,
     r"`obstacles\[0\]` must be an object with a `type`"),
    (_bad(obstacles=[3]), ValueError, r"`obstacles\[0\]` must be an object with a `type`"),
    (_bad(obstacles=[{"type": "cone", "center": [0, 0]}]), ValueError,
     r"`obstacles\[0\].type` must be one of \['circle', 'segment', 'box'\], got 'cone'"),
    (_bad(obstacles=[{"type": "circle", "center": [0, 0]}]), ValueError,
     r"`obstacles\[0\]` \(circle\) must have exactly the keys \['center', 'radius'\]"),
    (_bad(obstacles=[{"type": "circle", "center": [0, 0], "radius": -0.1}]), ValueError,
     r"`circle.radius` must be a finite number > 0.0, got -0.1"),
    (_bad(obstacles=[{"type": "segment", "start": [0, 0], "end": [1, 0], "half_width": -1}]),
     ValueError, r"`segment.half_width` must be a finite number >= 0.0"),
    (_bad(obstacles=[{"type": "segment", "start": [0, 0], "end": [1, 0, 0],
                      "half_width": 0.01}]), ValueError, r"`segment.end` must have shape \(2\)"),
    (_bad(obstacles=[{"type": "box", "low": [0, 0], "high": [0.1, 0]}]), ValueError,
     r"`box.high` must exceed `box.low` on every axis"),
    (_bad(obstacles=[{"type": "circle", "center": [0, 0, 0], "radius": 0.1}]), ValueError,
     r"`obstacles\[0\]` \(circle\) must be 2-D like the scenario, got 3-D"),
    (_bad(starts=[[0.0, 0.0, 0.0]]), ValueError, r"`starts` must have shape \(n, 2\)"),
    (_bad(goals=[[0.5, -0.5]]), ValueError, r"`goals` must have shape \(2, 2\), got shape"),
    (_bad(start_velocities=[[0, 0]]), ValueError, r"`start_velocities` must have shape"),
    (_bad(starts=[["a", 0], [0, 0]]), ValueError, r"`starts` must be numeric"),
    (_bad(goals=[[0.5, -0.5], [float("nan"), 0.0]]), ValueError, r"`goals` must be finite"),
    (_bad(starts=[], goals=[]), ValueError, r"`starts` must have shape \(n, 2\)"),
    (_bad(name=""), TypeError, r"`name` must be a non-empty string"),
    (_bad(dim=4), ValueError, r"`dim` must be 2 or 3, got 4"),
    (_bad(horizon=-1.0), ValueError, r"`horizon` must be a finite number > 0.0, got -1.0"),
    (_bad(horizon="ten"), TypeError, r"`horizon` must be a number, got 'ten'"),
    (_bad(drag=-0.5), ValueError, r"`drag` must be a finite number >= 0.0, got -0.5"),
    (_bad(radius=0.0), ValueError, r"`radius` must be a finite number > 0.0, got 0.0"),
    (_bad(velocity_cost=-1), ValueError, r"`velocity_cost` must be a finite number >= 0.0"),
    (_bad(max_acceleration=0), ValueError, r"`max_acceleration` must be a finite number > 0.0"),
    (_bad(room=[[-1, 1]]), ValueError, r"`room` must have shape \(2, 2\)"),
    (_bad(room=[[-0.01, 0.01], [-1, 1]]), ValueError, r"`room` must be wider than a drone"),
    (_bad(starts=[[-0.5, 0.5], [-0.49, 0.5]]), ValueError,
     r"`starts` overlap: drones 0 and 1 are closer than 2 \* radius"),
    (_bad(goals=[[0.5, -0.5], [0.51, -0.5]]), ValueError, r"`goals` overlap: drones 0 and 1"),
    (_bad(starts=[[-0.5, 0.5], [0.0, 0.05]]), ValueError,
     r"`starts\[1\]` = \[0.0, 0.05\] overlaps `obstacles\[0\]`"),
    (_bad(starts=[[-0.5, 0.5], [0.16, 0.26]]), ValueError,
     r"`starts\[1\]` = .* overlaps `obstacles\[1\]`"),
    (_bad(starts=[[-0.5, 0.5], [0.54, 0.0]]), ValueError,
     r"`starts\[1\]` = \[0.54, 0.0\] overlaps a wall of `room`"),
]


@pytest.mark.parametrize(("data", "error", "match"), BAD_FILES)
def test_invalid_files_are_rejected(tmp_path, data, error, match):
    path = _write(tmp_path, data)
    with pytest.raises(error, match=match) as info:
        load_scenario(path)
    assert str(path) in str(info.value)  # the message names the file


def test_box_obstacle_overlap_names_the_box(tmp_path):
    data = _bad(obstacles=[{"type": "box", "low": [0.3, 0.3], "high": [0.4, 0.4]}],
                starts=[[-0.5, 0.5], [0.35, 0.35]])
    with pytest.raises(ValueError, match=r"`starts\[1\]` = .* overlaps `obstacles\[0\]`"):
        load_scenario(_write(tmp_path, data))


def test_missing_file():
    with pytest.raises(FileNotFoundError):
        load_scenario("/nonexistent/scene.json")


def test_constructor_rejects_non_obstacles():
    with pytest.raises(TypeError, match=r"`obstacles\[0\]` must be a Circle, Segment or Box"):
        Scenario(name="x", dim=2, horizon=1.0, radius=0.1, starts=[[0, 0]], goals=[[1, 1]],
                 obstacles=({"type": "circle"},))


def test_make_scenario_errors():
    with pytest.raises(ValueError, match=r"scenario must be a built-in name .* got 'nope'"):
        make_scenario("nope")
    with pytest.raises(ValueError, match=r"unknown scenario option\(s\) \['agents'\]"):
        make_scenario("maze", agents=3)
    with pytest.raises(ValueError, match=r"`n_agents` can only be changed for room_swap"):
        make_scenario("maze", n_agents=5)
    with pytest.raises(ValueError, match=r"`n_agents` for room_swap must be 4 r \(e - r \+ 1\)"):
        make_scenario("room_swap", n_agents=6)
    with pytest.raises(ValueError, match=r"square rings need rings >= 1"):
        square_ring_points(2, 3)


# ------------------------------------------------------------------ built-ins
@pytest.mark.parametrize(("m", "rings", "levels"), [
    (4, (1, 1), [0.5]), (8, (1, 2), [0.5]), (16, (1, 4), [0.5]), (32, (2, 5), [0.5, 0.3]),
    (64, (2, 9), [0.5, 0.5 - 1 / 9])])
def test_room_swap_rings(m, rings, levels):
    s = make_scenario("room_swap", n_agents=m)
    assert s.n_agents == m and room_swap_rings(m) == rings
    np.testing.assert_allclose(s.goals, -s.starts)
    ring_of = np.max(np.abs(s.starts), axis=-1)  # each start lies on a square ring
    np.testing.assert_allclose(np.unique(ring_of.round(6)), sorted(levels), atol=1e-6)
    assert len(np.unique(s.starts.round(9), axis=0)) == m
    half = 0.525 + s.radius  # wall constraint on the centre at +/-0.525
    np.testing.assert_allclose(s.room, [[-half, half], [-half, half]])
    assert s.radius == 0.02


def test_room_swap_8_is_corners_and_midpoints():
    s = make_scenario("room_swap", n_agents=8)
    expected = {(x, y) for x in (-0.5, 0.0, 0.5) for y in (-0.5, 0.0, 0.5)} - {(0.0, 0.0)}
    assert {tuple(p) for p in s.starts.round(12) + 0.0} == expected


def test_room_swap_other_ring_sizes():
    s = make_scenario("room_swap", n_agents=12)  # one ring, 3 points per edge
    assert s.n_agents == 12
    np.testing.assert_allclose(np.max(np.abs(s.starts), axis=-1), 0.5)


def test_published_geometry():
    single = make_scenario("single_obstacle", drag=2.0)
    assert (single.n_agents, single.drag, single.radius) == (1, 2.0, 0.05)
    np.testing.assert_allclose(single.starts, [[-0.5, 0.5]])
    np.testing.assert_allclose(single.goals, [[0.5, -0.5]])
    assert single.obstacles[0].radius == 0.15
    four = make_scenario("four_agents")
    assert four.velocity_cost == 1.0 and four.n_agents == 4
    np.testing.assert_allclose(four.goals, -four.starts)
    maze = make_scenario("maze")
    assert len(maze.obstacles) == 26 and all(isinstance(o, Segment) for o in maze.obstacles)
    assert {o.half_width for o in maze.obstacles} == {0.015} and maze.radius == 0.02
    for s in (single, four, maze):
        np.testing.assert_allclose(s.room[:, 1], 0.525 + s.radius)
    swarm = make_scenario("swarm3d")
    assert (swarm.n_agents, swarm.dim, swarm.radius, swarm.room) == (100, 3, 0.2, None)
    np.testing.assert_allclose(swarm.starts, swarm.goals * [1, -1, -1] + [0, 0, 10])
    lows = sorted(o.low.tolist() for o in swarm.obstacles)
    assert lows == [[-1.8, -0.3, 0.2], [2.2, -0.8, 0.2]]
