"""The maze preset: default preset choice, the route initial guess, (slow) a feasible plan."""

import argparse
import json

import numpy as np
import pytest

from planners.commands.plan import build_config
from planners.guesses.grid import grid_routes, route_states, smooth_route
from planners.pipeline import DEFAULT_PRESET, plan_scenario
from planners.problem import ControlProblem
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.presets import PRESETS, default_preset, preset
from tsymp_env.builtins import make_scenario
from tsymp_env.geometry import clearances_numpy


def _args(**kw):
    base = {"preset": None, "config": None, "steps_scale": None}
    return argparse.Namespace(**{**base, **kw})


@pytest.mark.parametrize("name, options, expected", [
    ("maze", {}, "fast-maze"), ("maze", {"drag": 1.0}, "fast-maze"),
    ("room_swap", {}, "fast"), ("room_swap", {"n_agents": 32}, "fast"),
    ("room_swap", {"n_agents": 64}, "fast-large"), ("room_swap", {"n_agents": 128}, "fast-large"),
    ("four_agents", {}, "fast-four_agents"), ("swarm3d", {}, "fast-swarm3d-large"),
    ("single_obstacle", {}, "fast")])
def test_default_preset_of_the_builtins_and_of_renamed_copies(name, options, expected):
    scenario = make_scenario(name, **options)
    for copy in (scenario, scenario.replace(name="my_file"), scenario.replace(name="room_swap")):
        assert default_preset(copy) == expected
        assert build_config(_args(), copy) == (preset(expected), expected)
    assert expected in PRESETS
    assert preset("fast-large").initial_guess == "optimised"
    assert preset("fast-large").penalty == "sum"
    assert (preset("fast-large").drone_width, preset("fast-large").neighbours) == (4, 8)
    assert preset("fast-swarm3d").initial_guess == "slots"


def test_default_preset_needs_a_scenario():
    with pytest.raises(TypeError, match="`scenario` must be a Scenario, got str"):
        default_preset("maze")


def test_fast_is_still_the_library_default():
    assert DEFAULT_PRESET == "fast"
    assert default_preset(make_scenario("room_swap")) == DEFAULT_PRESET
    assert preset("fast").initial_guess == "latent"
    assert preset("fast-maze").initial_guess == "routes"


def test_build_config_picks_fast_maze_only_without_preset_and_config(tmp_path):
    maze = make_scenario("maze")
    assert build_config(_args(), maze) == (preset("fast-maze"), "fast-maze")
    assert build_config(_args(), make_scenario("room_swap")) == (preset("fast"), "fast")
    assert build_config(_args(preset="fast"), maze) == (preset("fast"), "fast")
    # Without a scenario (tsymp demo) the default stays "fast".
    assert build_config(_args())[1] == "fast"
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"eps0": 1e-3}))
    config, name = build_config(_args(config=str(path)), maze)
    assert name is None and config == preset("fast").replace(eps0=1e-3)
    # A file naming its own preset is not labelled with another one.
    path.write_text(json.dumps({"preset": "fast-large", "eps0": 1e-3}))
    config, name = build_config(_args(config=str(path)), maze)
    assert name is None and config == preset("fast-large").replace(eps0=1e-3)


def test_initial_guess_is_validated():
    with pytest.raises(ValueError, match="`initial_guess` must be one of"):
        TSympOCNetConfig(initial_guess="straight")
    with pytest.raises(ValueError, match="cannot be combined with `initial_guess='routes'`"):
        TSympOCNetConfig(initial_guess="routes", warmup=True)


@pytest.fixture(scope="module")
def maze_problem():
    return ControlProblem.from_scenario(make_scenario("maze"))


def test_grid_routes_join_start_and_goal_without_touching_a_wall(maze_problem):
    sc = make_scenario("maze")
    routes = grid_routes(maze_problem)
    assert len(routes) == sc.n_agents
    for i, route in enumerate(routes):
        np.testing.assert_allclose(route[0], sc.starts[i])
        np.testing.assert_allclose(route[-1], sc.goals[i])
        smooth = smooth_route(route, maze_problem, iterations=20)
        np.testing.assert_allclose(smooth[[0, -1]], route[[0, -1]])
        for r in (route[1:-1], smooth[1:-1]):  # the ends are the corners (walls 5 mm away)
            c = clearances_numpy(r[:, None, :], maze_problem.geometry, maze_problem.radius)
            assert c["obstacles"].min() >= 0.005 and c["walls"].min() >= 0.0


def test_route_states_rest_to_rest_along_the_route():
    route = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])  # arc length 3
    t = np.linspace(0.0, 10.0, 2001)
    x = route_states([route], t, 10.0)
    w, v = x[:, :2], x[:, 2:]
    np.testing.assert_allclose(w[[0, -1]], route[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-12)
    # at T/2 the drone has covered half the arc length: 1.5 along the route is (1, 0.5)
    np.testing.assert_allclose(w[1000], [1.0, 0.5], atol=1e-12)
    # speed is the cubic's: S (6 tau - 6 tau^2) / T, largest at T/2
    np.testing.assert_allclose(np.linalg.norm(v[1000]), 3.0 * 1.5 / 10.0, rtol=1e-9)


def test_grid_routes_errors():
    three_d = ControlProblem.from_scenario(make_scenario("swarm3d"))
    with pytest.raises(ValueError, match="needs a problem with a room"):
        grid_routes(three_d)
    maze = ControlProblem.from_scenario(make_scenario("maze"))
    with pytest.raises(ValueError, match="`cell` must be > 0"):
        grid_routes(maze, cell=0.0)
    with pytest.raises(ValueError, match="no grid path"):
        grid_routes(maze, margin=0.3)


@pytest.mark.slow
@pytest.mark.slow_ci
@pytest.mark.usefixtures("jax_compile_cache")
def test_fast_maze_plan_has_no_violation():
    plan = plan_scenario("maze", preset="fast-maze", seed=0).plan
    m = plan.meta.metrics
    assert m["min_pair_clearance"] >= 0.0
    assert m["min_obstacle_clearance"] >= 0.0
    assert m["min_wall_clearance"] >= 0.0
    assert m["terminal_error"] < 1e-6
    assert plan.meta.config["initial_guess"] == "routes"
    assert np.isfinite(m["cost"]) and np.isfinite(m["hamiltonian_residual"])
