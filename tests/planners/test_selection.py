"""Pipeline selection from a scenario's content, and the cheap infeasibility proofs."""

import numpy as np
import pytest

from planners.selection import choose_preset, prove_infeasible, scenario_features
from planners.tsympocnet.presets import LARGE_SWARM, PRESETS, default_preset
from tsymp_env.builtins import make_scenario
from tsymp_env.scenario import Box, Circle, Scenario, Segment

_ROOM = [[-0.545, 0.545], [-0.545, 0.545]]
# The built-ins with their default sizes and the sizes and drags the tests use.
BUILTINS = [("single_obstacle", {}), ("single_obstacle", {"drag": 1.0}),
            ("single_obstacle", {"drag": 2.0}), ("four_agents", {}), ("maze", {}),
            ("maze", {"drag": 1.0}), ("swarm3d", {})] + [
    ("room_swap", {"n_agents": n}) for n in (4, 8, 16, 32, 64, 128)]


@pytest.mark.parametrize("name, options", BUILTINS)
def test_builtins_and_renamed_copies_get_the_published_default(name, options):
    scenario = make_scenario(name, **options)
    # The reference: the presets the built-ins were measured with (docs/planner.md).
    expected = {"maze": "fast-maze", "swarm3d": "fast-swarm3d-large",
                "four_agents": "fast-four_agents"}.get(name)
    if expected is None:
        expected = "fast-large" if scenario.n_agents >= 64 else "fast"
    preset, reason = choose_preset(scenario)
    assert preset == expected and preset in PRESETS and reason
    renamed = scenario.replace(name="warehouse")
    assert choose_preset(renamed) == (preset, reason)
    assert default_preset(renamed) == preset


def _two_drones(obstacles=(), *, dim=2, room=_ROOM, **kw) -> Scenario:
    starts = np.array([[-0.4, 0.2], [-0.4, -0.2]])
    goals = np.array([[0.4, 0.2], [0.4, -0.2]])
    if dim == 3:
        starts, goals = (np.pad(a, ((0, 0), (0, 1))) for a in (starts, goals))
        room = None if room is None else [*room, [-0.545, 0.545]]
    return Scenario(name="hand_made", dim=dim, horizon=10.0, radius=0.02, room=room,
                    starts=starts, goals=goals, obstacles=tuple(obstacles), **kw)


def test_features_count_blocked_lines_by_type():
    wall = Segment(start=[0.0, 0.1], end=[0.0, 0.3], half_width=0.01)  # across drone 0 only
    far = Circle(center=[0.0, -0.45], radius=0.05)  # blocks nobody
    f = scenario_features(_two_drones([wall, far], drag=0.7, velocity_cost=0.5))
    assert (f.dim, f.n_agents, f.has_room) == (2, 2, True)
    assert (f.n_circles, f.n_segments, f.n_boxes) == (1, 1, 0)
    assert (f.blocked_by_segments, f.blocked_by_circles, f.blocked_by_boxes) == (1, 0, 0)
    assert f.line_conflicts == 0 and f.blocked_lines == 1
    assert (f.drag, f.velocity_cost, f.moving_boundary) == (0.7, 0.5, False)
    assert choose_preset(_two_drones([wall]))[0] == "fast-maze"


def test_features_see_head_on_lines_and_moving_boundaries():
    scenario = Scenario(name="head_on", dim=2, horizon=5.0, radius=0.02, room=_ROOM,
                        starts=[[-0.4, 0.0], [0.4, 0.0]], goals=[[0.4, 0.0], [-0.4, 0.0]],
                        start_velocities=[[0.1, 0.0], [0.0, 0.0]])
    f = scenario_features(scenario)
    assert f.line_conflicts == 1 and f.moving_boundary and f.blocked_lines == 0
    assert choose_preset(scenario)[0] == "fast"


@pytest.mark.parametrize("dim, room, expected", [
    (2, _ROOM, "fast-maze"), (2, None, "fast-swarm3d"), (3, None, "fast-swarm3d"),
    (3, _ROOM, "fast-swarm3d")])
def test_boxes_across_the_lines_choose_routes_in_a_2d_room_else_slots(dim, room, expected):
    box = Box(low=[-0.05, -0.3] + [-0.1] * (dim - 2), high=[0.05, 0.3] + [0.1] * (dim - 2))
    scenario = _two_drones([box], dim=dim, room=room)
    assert scenario_features(scenario).blocked_by_boxes == 2
    preset, reason = choose_preset(scenario)
    assert preset == expected and "boxes" in reason


def test_circles_alone_keep_fast_unless_every_drone_swaps_round_them():
    one = _two_drones([Circle(center=[0.0, 0.2], radius=0.05)])
    assert choose_preset(one)[0] == "fast"
    four = make_scenario("four_agents").replace(name="roundabout", velocity_cost=0.0)
    assert choose_preset(four)[0] == "fast-four_agents"


def _enclosed_goal(gap_length: float = 0.0) -> Scenario:
    """Drone 1's goal (0.3, 0) inside a square of wall segments; with gap_length > 0 the
    top wall stops short of the top-left corner, leaving a gap of gap_length - 0.02."""
    hw = 0.01
    walls = (Segment(start=[0.2, -0.1], end=[0.4, -0.1], half_width=hw),
             Segment(start=[0.4, -0.1], end=[0.4, 0.1], half_width=hw),
             Segment(start=[0.4, 0.1], end=[0.2 + gap_length, 0.1], half_width=hw),
             Segment(start=[0.2, 0.1], end=[0.2, -0.1], half_width=hw))
    return Scenario(name="enclosed", dim=2, horizon=10.0, radius=0.02, room=_ROOM,
                    starts=[[-0.4, 0.3], [-0.4, 0.0]], goals=[[0.4, 0.3], [0.3, 0.0]],
                    obstacles=walls)


def test_an_enclosed_goal_is_reported_naming_the_drone():
    found = prove_infeasible(_enclosed_goal())
    assert [(p.kind, p.drone) for p in found] == [("disconnected", 1)]
    assert found[0].obstacle in (0, 1, 2, 3)
    assert found[0].message.startswith("drone 1 cannot reach its goal [0.3, 0.0]")
    assert f"obstacles[{found[0].obstacle}] (segment)" in found[0].message
    assert "enclosed" in found[0].message


def test_a_gap_narrower_than_the_drone_is_what_cuts_it_off():
    narrow = prove_infeasible(_enclosed_goal(gap_length=0.05))  # gap 0.03 < 2 C_d = 0.04
    assert [p.drone for p in narrow] == [1]
    assert "narrower than the drone" in narrow[0].message
    assert prove_infeasible(_enclosed_goal(gap_length=0.07)) == []  # gap 0.05: passable


def test_a_margin_that_makes_a_start_overlap_is_reported():
    wall = Segment(start=[-0.37, -0.3], end=[-0.37, -0.1], half_width=0.0)  # 1 cm from drone 1
    scenario = _two_drones([wall])
    assert prove_infeasible(scenario) == []
    found = prove_infeasible(scenario, margin=0.02)
    assert [(p.kind, p.drone, p.obstacle) for p in found] == [("overlap", 1, 0)]
    assert "drone 1's start [-0.4, -0.2] overlaps obstacles[0] (segment)" in found[0].message


@pytest.mark.parametrize("name, options", BUILTINS[:7])
def test_no_proof_for_builtins_that_have_plans(name, options):
    assert prove_infeasible(make_scenario(name, **options)) == []


def test_bad_input_errors():
    with pytest.raises(TypeError, match="`scenario` must be a Scenario"):
        scenario_features("maze")
    with pytest.raises(TypeError, match="`scenario` must be a Scenario"):
        prove_infeasible({"name": "maze"})
    with pytest.raises(ValueError, match="`margin` must be a finite number >= 0, got -0.1"):
        prove_infeasible(_enclosed_goal(), margin=-0.1)
    with pytest.raises(ValueError, match="`max_cells` must be an int >= 64, got 10"):
        prove_infeasible(_enclosed_goal(), max_cells=10)
    with pytest.raises(TypeError, match="`scenario` must be a Scenario, got int"):
        default_preset(3)


def test_spheres_across_3d_lines_choose_slots():
    sphere = Circle(center=[0.0, 0.2, 0.0], radius=0.1)  # across drone 0's line only
    scenario = _two_drones([sphere], dim=3, room=None)
    assert scenario_features(scenario).blocked_by_circles == 1
    assert choose_preset(scenario)[0] == "fast-swarm3d"


@pytest.mark.parametrize("obstacle", [
    Box(low=[-0.05, -0.6, -0.6], high=[0.05, 0.6, 0.6]),  # a wall of a box across every line
    Circle(center=[0.0, 0.0, 0.0], radius=0.3)])  # a sphere across every line
def test_slot_scenarios_from_the_large_swarm_size_take_the_large_preset(obstacle):
    def lanes(m: int) -> Scenario:  # m parallel lanes in x, blocked in the middle
        y = np.linspace(-0.25, 0.25, m)
        starts = np.stack([np.full(m, -0.8), y, np.zeros(m)], axis=-1)
        goals = starts * [-1.0, 1.0, 1.0]
        return Scenario(name="lanes", dim=3, horizon=10.0, radius=0.002, room=None,
                        starts=starts, goals=goals, obstacles=[obstacle])

    for m, expected in ((LARGE_SWARM - 1, "fast-swarm3d"), (LARGE_SWARM, "fast-swarm3d-large")):
        scenario = lanes(m)
        assert scenario_features(scenario).blocked_lines == m
        preset, reason = choose_preset(scenario)
        assert preset == expected and reason.startswith(f"{m} of {m} straight lines")
    assert f"{LARGE_SWARM} drones (>= {LARGE_SWARM})" in reason
    large = PRESETS["fast-swarm3d-large"]
    assert large.initial_guess == "optimised" and (large.drone_width, large.neighbours) == (4, 8)
