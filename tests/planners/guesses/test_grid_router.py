"""The grid router shared by both planners' grid guesses, in 2-D and 3-D."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planners.baselines.collocation.warm_start import grid_path_guess
from planners.guesses.grid import (
    grid_edges,
    grid_points,
    grid_routes,
    nearest_free,
    polyline_at,
    shortest_grid_paths,
)
from planners.problem import ControlProblem
from tsymp_env.geometry import static_clearances
from tsymp_env.scenario import Box, Scenario


@pytest.mark.parametrize("shape, seed", [((4, 5), 0), ((4, 5), 1), ((3, 4, 3), 0),
                                         ((3, 4, 3), 2)])
def test_edges_join_exactly_the_free_neighbours(shape: tuple[int, ...], seed: int) -> None:
    """Against brute force: an edge for every ordered pair of free cells one step apart in
    every axis (8- or 26-connected), of length spacing times their distance in cells."""
    free = np.random.default_rng(seed).uniform(size=int(np.prod(shape))) > 0.3 * (seed > 0)
    rows, cols, lengths = grid_edges(shape, free, 0.5)
    cells = list(itertools.product(*[range(n) for n in shape]))
    want = {}
    for a, ca in enumerate(cells):
        for b, cb in enumerate(cells):
            step = np.subtract(cb, ca)
            if a != b and free[a] and free[b] and np.max(np.abs(step)) == 1:
                want[a, b] = 0.5 * np.linalg.norm(step)
    got = {(int(r), int(c)): float(w) for r, c, w in zip(rows, cols, lengths)}
    assert len(got) == len(rows) == len(want)
    assert got.keys() == want.keys()
    assert all(got[k] == pytest.approx(want[k], rel=1e-15) for k in want)


def test_grid_points_follow_the_index_order() -> None:
    axes = [np.array([0.0, 1.0]), np.array([10.0, 20.0, 30.0])]
    pts = grid_points(axes)
    assert pts.shape == (6, 2)
    np.testing.assert_array_equal(pts[4], [1.0, 20.0])  # index 1 * 3 + 1


@pytest.mark.parametrize("dim", [2, 3])
def test_open_grid_shortest_path_has_the_octile_length(dim: int) -> None:
    """On a free grid the shortest path goes diagonally first: its length is the sum of
    the sorted step counts weighted by sqrt(k) for the k-axis diagonal it uses."""
    shape = (6,) * dim
    pts = grid_points([np.arange(6.0)] * dim)
    free = np.ones(len(pts), bool)
    edges = grid_edges(shape, free, 1.0)
    goal_cell = (5, 2, 3)[:dim]
    goal = int(np.ravel_multi_index(goal_cell, shape))
    (path,) = shortest_grid_paths(len(pts), edges, [0], [goal])
    assert path[0] == 0 and path[-1] == goal
    steps = np.linalg.norm(np.diff(pts[path], axis=0), axis=1)
    counts = np.sort(goal_cell)[::-1]
    # e.g. 2-D (5, 2): 2 diagonals and 3 straight steps
    want = sum((counts[k] - (counts[k + 1] if k + 1 < dim else 0)) * np.sqrt(k + 1)
               for k in range(dim))
    assert steps.sum() == pytest.approx(want, rel=1e-12)
    assert np.all(np.isin(np.round(steps**2).astype(int), np.arange(1, dim + 1)))


def test_a_closed_wall_leaves_no_path_and_nearest_free_skips_blocked_cells() -> None:
    pts = grid_points([np.arange(5.0), np.arange(5.0)])
    free = pts[:, 0] != 2.0  # the column x = 2 blocked
    edges = grid_edges((5, 5), free, 1.0)
    paths = shortest_grid_paths(len(pts), edges, [0, 0], [24, 4])
    assert paths[0] is None
    np.testing.assert_array_equal(paths[1], [0, 1, 2, 3, 4])
    i, d = nearest_free(pts, free, np.array([2.2, 1.0]))
    np.testing.assert_array_equal(pts[i], [3.0, 1.0])
    assert d == pytest.approx(0.8)


def test_polyline_at_walks_the_arc_length() -> None:
    route = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0]])  # a repeated vertex
    w, tangent, length = polyline_at(route, np.array([0.0, 0.25, 0.5, 1.0]))
    assert length == pytest.approx(3.0)
    np.testing.assert_allclose(w, [[0, 0], [0.75, 0], [1, 0.5], [1, 2]], atol=1e-12)
    np.testing.assert_allclose(tangent, [[1, 0], [1, 0], [0, 1], [0, 1]], atol=1e-12)


def _box_room_3d(n_agents: int = 2, room: bool = True) -> Scenario:
    """Drones across a 3-D room with a box in the middle."""
    starts = np.array([[-0.8, 0.0, 0.0], [0.8, 0.1, 0.0]])[:n_agents]
    return Scenario(name="box_room", dim=3, horizon=10.0, radius=0.05, starts=starts,
                    goals=starts * [-1.0, 1.0, 1.0],
                    room=np.array([[-1.0, 1.0]] * 3) if room else None,
                    obstacles=(Box(low=np.full(3, -0.3), high=np.full(3, 0.3)),))


def test_grid_routes_go_round_a_box_in_3d() -> None:
    problem = ControlProblem.from_scenario(_box_room_3d())
    routes = grid_routes(problem, margin=0.02, cell=0.1)
    for route, start, goal in zip(routes, problem.positions(problem.x0),
                                  problem.positions(problem.xT)):
        np.testing.assert_allclose(route[[0, -1]], np.stack([start, goal]))
        inner = route[1:-1]
        clear = np.asarray(static_clearances(inner, problem.geometry, problem.radius))
        assert clear.min() >= 0.02
        # the straight line goes through the box: the route leaves its axis by > 0.3
        assert np.max(np.linalg.norm(inner[:, 1:] - np.asarray(start)[1:], axis=1)) > 0.3


def test_grid_routes_need_a_room() -> None:
    problem = ControlProblem.from_scenario(_box_room_3d(room=False))
    with pytest.raises(ValueError, match="needs a problem with a room"):
        grid_routes(problem)


def test_ipopt_grid_guess_goes_round_a_box_in_3d() -> None:
    scenario = _box_room_3d(n_agents=1)
    guess = grid_path_guess(scenario, 40, cells=15)
    w = guess.states[:, :3]
    np.testing.assert_allclose(w[[0, -1]], np.stack([scenario.starts[0], scenario.goals[0]]),
                               atol=1e-12)
    clear = np.asarray(static_clearances(w, scenario.geometry(), scenario.radius))
    assert clear.min() > 0


def _two_drone_room() -> Scenario:
    """Two drones crossing an open room, one behind the other."""
    return Scenario(name="open_room", dim=2, horizon=10.0, radius=0.02,
                    room=[[-0.5, 0.5], [-0.5, 0.5]],
                    starts=[[-0.4, 0.0], [-0.4, 0.1]], goals=[[0.4, 0.0], [0.4, 0.1]])


def test_grid_routes_of_some_drones_keep_away_from_the_paths_to_avoid() -> None:
    problem = ControlProblem.from_scenario(_two_drone_room())
    alone, both = grid_routes(problem, cell=0.02, order=[1]), grid_routes(problem, cell=0.02)
    assert len(alone) == 1 and len(both) == 2  # only the drones routed, in index order
    np.testing.assert_allclose(alone[0][[0, -1]], [[-0.4, 0.1], [0.4, 0.1]])
    # drone 1's own straight lane, given as a path to avoid, pushes its route off it
    lane = np.stack([np.linspace(-0.4, 0.4, 81), np.full(81, 0.1)], axis=-1)
    (pushed,) = grid_routes(problem, cell=0.02, order=[1], avoid=[lane], avoid_radius=0.05)
    assert np.max(np.abs(alone[0][:, 1] - 0.1)) < 1e-9  # the free route is the lane
    middle = pushed[np.abs(pushed[:, 0]) < 0.2]
    assert np.min(np.abs(middle[:, 1] - 0.1)) >= 0.05 - 1e-9  # off the lane by the radius


def test_grid_routes_refuse_a_repeated_or_unknown_drone() -> None:
    problem = ControlProblem.from_scenario(_two_drone_room())
    for order in ([1, 1], [2]):
        with pytest.raises(ValueError, match="distinct drones of 0..1"):
            grid_routes(problem, cell=0.05, order=order)
