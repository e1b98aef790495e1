"""verify_plan: continuous-time clearances, boundary conditions, the open-loop check."""

import numpy as np
import pytest

from planners.guesses.closed_form import cubic_plan
from planners.plan import Plan
from planners.validation.verify import Tolerances, verify_plan
from tests.plan_helpers import parallel_lanes
from tsymp_env.metrics import clearance_minima
from tsymp_env.scenario import Box, Circle, Scenario, Segment


def _line_scenario(obstacles=(), starts=((-0.3, 0.0),), goals=((0.3, 0.0),)) -> Scenario:
    return Scenario(name="line", dim=2, horizon=10.0, radius=0.02, starts=starts,
                    goals=goals, obstacles=tuple(obstacles))


def _jump_plan(scenario: Scenario, t_jump: float = 5.0, width: float = 0.01,
               n_points: int = 20001) -> Plan:
    """Every drone rests at its start, moves in a straight line to its goal during
    [t_jump, t_jump + width], then rests at its goal (positions on a fine grid)."""
    times = np.linspace(0.0, scenario.horizon, n_points)
    s = np.clip((times - t_jump) / width, 0.0, 1.0)[:, None, None]
    pos = scenario.starts[None] + s * (scenario.goals - scenario.starts)[None]
    vel = np.gradient(pos, times, axis=0)
    vel[0], vel[-1] = 0.0, 0.0
    base = cubic_plan(scenario, 3)
    return Plan(times, pos, vel, np.zeros_like(pos), np.zeros((*pos.shape[:2], 4)), base.meta)


@pytest.mark.parametrize("drag", [0.0, 1.0])
@pytest.mark.parametrize("n_agents", [2, 4])
def test_cubic_plan_on_parallel_lanes_is_feasible(n_agents, drag):
    scenario = parallel_lanes(n_agents, drag=drag)
    report = verify_plan(cubic_plan(scenario))
    assert report.feasible and not report.failures, report.message()
    # The lanes are 0.6 / (M - 1) apart and never approach: that minus 2 C_d.
    assert report.worst("pair").value == pytest.approx(0.6 / (n_agents - 1) - 0.04, abs=1e-9)
    assert report.worst("open_loop").value < 1e-5  # drag re-integrated as planned
    assert report.message().startswith("feasible")


def test_crossing_between_grid_samples_is_caught():
    scenario = _line_scenario(starts=((-0.3, 0.0), (0.3, 0.0)), goals=((0.3, 0.0), (-0.3, 0.0)))
    plan = _jump_plan(scenario, t_jump=5.0, width=0.01)  # crossing inside [5.00, 5.01]
    grid = np.linspace(0.0, 10.0, 1001)
    sampled = np.stack([np.stack([np.interp(grid, plan.times, plan.positions[:, i, d])
                                  for d in range(2)], -1) for i in range(2)], 1)
    assert clearance_minima(scenario, sampled)["min_pair_clearance"] > 0.5  # every sample clear
    report = verify_plan(plan, n_times=1001)
    assert not report.feasible
    pair = report.worst("pair")
    assert not pair.passed and pair.drones == (0, 1)
    assert pair.value == pytest.approx(-0.04, abs=1e-9)  # they pass through each other
    assert 5.0 < pair.time < 5.01 and pair.time == pytest.approx(5.005, abs=1e-6)
    assert "drones 0 and 1 overlap by 4.0 cm at t = 5.00 s" in report.message()


def test_thin_wall_jumped_between_samples_is_caught():
    wall = Segment(start=[0.0, -0.2], end=[0.0, 0.2], half_width=0.001)
    scenario = _line_scenario([wall])
    report = verify_plan(_jump_plan(scenario, t_jump=3.1, width=0.01))
    check = report.worst("obstacle")
    assert not check.passed and check.obstacle == 0 and check.obstacle_type == "segment"
    assert check.value == pytest.approx(-0.021, abs=1e-6)  # half-width + C_d deep at x = 0
    assert 3.1 < check.time < 3.11


def test_obstacle_penetration_names_index_type_and_depth():
    # Columns of the clearances are ordered circles, segments, boxes; the report must
    # name the scenario's own index (2) of the segment the drone flies through.
    obstacles = [Box(low=[0.3, 0.3], high=[0.4, 0.4]), Circle(center=[-0.3, 0.35], radius=0.05),
                 Segment(start=[0.0, -0.1], end=[0.0, 0.1], half_width=0.01)]
    report = verify_plan(cubic_plan(_line_scenario(obstacles), 1001))
    failures = [c for c in report.failures if c.kind == "obstacle"]
    assert len(failures) == 1
    check = failures[0]
    assert (check.obstacle, check.obstacle_type, check.drones) == (2, "segment", (0,))
    assert check.value == pytest.approx(-0.03, abs=1e-6) and check.time == pytest.approx(5.0)
    assert check.message() == "drone 0 is 3.0 cm inside wall segment 2 at t = 5.00 s"


def test_wall_of_the_room_is_reported_with_its_side():
    scenario = parallel_lanes(2)
    plan = cubic_plan(scenario, 1001)
    bad = plan._replace(positions=plan.positions + np.array([0.0, 0.3]) * np.sin(
        np.pi * plan.times / 10.0)[:, None, None])
    check = [c for c in verify_plan(bad).failures if c.kind == "wall"][0]
    assert check.drones == (1,) and check.obstacle == 3  # axis y, high wall
    # At t = 5 drone 1 is at y = 0.3 + 0.3 = 0.6: 0.545 - 0.6 - C_d beyond the wall.
    assert check.value == pytest.approx(0.545 - 0.6 - 0.02, abs=1e-9)
    assert check.time == pytest.approx(5.0)
    assert "high y wall of the room" in check.message()


def test_boundary_errors_are_reported():
    scenario = parallel_lanes(3)
    plan = cubic_plan(scenario, 1001)
    moved = scenario.replace(goals=scenario.goals + np.array([[0.0, 0.0], [0.005, 0.0],
                                                              [0.0, 0.0]]))
    report = verify_plan(plan, moved)
    goal = [c for c in report.failures if c.kind == "goal"]
    assert [c.drones for c in goal] == [(1,)] and goal[0].value == pytest.approx(0.005)
    assert goal[0].message() == "drone 1 ends 5.0 mm from its goal"
    assert report.worst("start").passed
    faster = scenario.replace(start_velocities=np.full((3, 2), 0.1))
    velocity = verify_plan(plan, faster).worst("start_velocity")
    assert not velocity.passed and velocity.value == pytest.approx(0.1 * np.sqrt(2))


def test_controls_that_do_not_reproduce_the_positions_fail_open_loop():
    scenario = parallel_lanes(2, drag=0.5)
    plan = cubic_plan(scenario, 1001)
    assert verify_plan(plan).feasible
    report = verify_plan(plan._replace(controls=1.2 * plan.controls))
    assert [c.kind for c in report.failures] == ["open_loop", "open_loop"]
    assert report.open_loop_terminal_error > 0.01
    assert "flown open loop, drone" in report.message()


def test_controls_beyond_max_acceleration_are_flagged():
    scenario = parallel_lanes(2, max_acceleration=0.03)  # the cubic's |u| reaches 0.048
    check = verify_plan(cubic_plan(scenario, 1001)).worst("control")
    assert not check.passed and check.value == pytest.approx(0.048 - 0.03, abs=1e-4)


def test_the_margin_is_ignored_only_the_true_radius_counts():
    scenario = parallel_lanes(4)  # lanes 0.2 apart: clearance 0.16 with C_d = 0.02
    plan = cubic_plan(scenario, 1001, margin=0.1)  # planned with C_d + 0.1: would be -0.04
    assert plan.margin == 0.1 and verify_plan(plan).feasible


def test_tolerance_lets_a_small_overlap_pass():
    scenario = _line_scenario(starts=((-0.3, 0.0), (0.3, 0.0)), goals=((0.3, 0.039), (-0.3, 0.0)))
    plan = cubic_plan(scenario, 1001)
    value = verify_plan(plan).worst("pair").value
    assert value < 0
    loose = verify_plan(plan, tolerance=Tolerances(clearance=-value + 1e-6, position=1e-3))
    assert loose.worst("pair").passed


def test_bad_input_errors():
    plan = cubic_plan(parallel_lanes(2), 11)
    with pytest.raises(TypeError, match="`plan` must be a planners.plan.Plan"):
        verify_plan(plan._asdict())
    with pytest.raises(TypeError, match="`scenario` must be a Scenario"):
        verify_plan(plan, "lanes_2")
    with pytest.raises(ValueError, match="`n_times` must be an int >= 3, got 2"):
        verify_plan(plan, n_times=2)
    with pytest.raises(ValueError, match="`hold` must be 'midpoint' or 'start'"):
        verify_plan(plan, hold="end")
    with pytest.raises(ValueError, match=r"`plan.positions` must have shape \(11, 3, 2\)"):
        verify_plan(plan, parallel_lanes(3))
    with pytest.raises(ValueError, match="`plan.times` must increase strictly from 0 to T"):
        verify_plan(plan, parallel_lanes(2, horizon=5.0))
    with pytest.raises(ValueError, match="`plan.controls` holds non-finite values"):
        verify_plan(plan._replace(controls=np.full_like(plan.controls, np.nan)))
    with pytest.raises(ValueError, match=r"`Tolerances.position` must be a finite number >= 0"):
        Tolerances(position=-1.0)
    with pytest.raises(TypeError, match="`tolerance` must be a Tolerances"):
        verify_plan(plan, tolerance=1e-3)
    with pytest.raises(ValueError, match="`kind` must be one of"):
        verify_plan(plan).worst("pairs")
