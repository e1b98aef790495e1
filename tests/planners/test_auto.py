"""The auto pipeline: proof before training, verified plans, the ladder, loud failure.

The network rungs are stood in for by closed-form plans (straight cubics, which go
through the obstacle) so that the ladder's control flow runs in seconds; verification,
the flight in the environment and the IPOPT polish are the real ones.
"""

from __future__ import annotations

import numpy as np
import pytest
from needs import needs_extra
from plan_helpers import cubic_plan, parallel_lanes

import planners.auto as auto
from planners.auto import AutoOptions, InfeasibleScenarioError, plan_auto
from planners.pipeline import PlanResult
from planners.tsympocnet.presets import preset
from planners.verdict import fly_plan, judge_plan
from tsymp_env.scenario import Box, Circle, Scenario, Segment

ROOM = [[-0.6, 0.6], [-0.6, 0.6]]


def _one_obstacle() -> Scenario:
    """One drone whose straight line passes just beside the centre of a circle."""
    return Scenario(name="beside_circle", dim=2, horizon=10.0, drag=0.0, radius=0.05,
                    room=ROOM, starts=[[-0.5, 0.0]], goals=[[0.5, 0.0]],
                    obstacles=[Circle(center=[0.0, 0.03], radius=0.12)])


def _enclosed_goal() -> Scenario:
    walls = [Segment(start=a, end=b, half_width=0.01)
             for a, b in (([0.2, 0.2], [0.4, 0.2]), ([0.4, 0.2], [0.4, 0.4]),
                          ([0.4, 0.4], [0.2, 0.4]), ([0.2, 0.4], [0.2, 0.2]))]
    return Scenario(name="enclosed", dim=2, horizon=10.0, drag=0.0, radius=0.03, room=ROOM,
                    starts=[[-0.4, -0.4], [-0.4, 0.4]], goals=[[0.3, 0.3], [0.4, -0.4]],
                    obstacles=walls)


def _judged(plan, scenario, fly):
    """What plan_scenario returns: the plan with its verdict."""
    verdict = judge_plan(plan, scenario, fly=fly)
    return PlanResult(plan=verdict.plan, params=None, history=[], verdict=verdict)


@pytest.fixture
def straight_lines(monkeypatch):
    """Every network rung returns the straight cubic; counts the calls."""
    calls = []

    def fake(scenario, *, config, seed, margin, n_times, progress, fly):
        calls.append((config.initial_guess, margin, config.adam_steps))
        return _judged(cubic_plan(scenario, 401), scenario, fly)

    monkeypatch.setattr(auto, "plan_scenario", fake)
    return calls


def test_an_enclosed_goal_is_refused_before_training(monkeypatch):
    def no_training(*args, **kwargs):
        raise AssertionError("trained although the scenario is proven infeasible")

    monkeypatch.setattr(auto, "plan_scenario", no_training)
    with pytest.raises(InfeasibleScenarioError, match=r"drone 0 cannot reach its goal") as err:
        plan_auto(_enclosed_goal())
    assert [r.drone for r in err.value.reasons] == [0]
    assert err.value.reasons[0].obstacle in range(4)


def test_a_feasible_first_attempt_ends_the_ladder(straight_lines):
    result = plan_auto(parallel_lanes(2), AutoOptions(ipopt=False))
    assert result.feasible and result.report.feasible and result.flight["success"]
    assert [a.rung for a in result.attempts] == ["chosen preset"]
    assert len(straight_lines) == 1
    metrics = result.plan.meta.metrics
    assert metrics["feasible"] is True and metrics["attempts"][0]["feasible"] is True


def test_the_ladder_climbs_every_rung_then_the_ipopt_polish_succeeds(straight_lines):
    needs_extra("casadi", "ipopt")
    scenario = _one_obstacle()
    result = plan_auto(scenario, AutoOptions(margin=0.002))
    names = [a.rung for a in result.attempts]
    assert names == ["chosen preset", "initial guess routes", "initial guess slots",
                     "initial guess roundabout", "margin 6 mm", "steps x2",
                     "IPOPT polish from the best plan"]
    guesses = [c[0] for c in straight_lines]
    assert guesses == [preset("fast").initial_guess, "routes", "slots", "roundabout",
                       preset("fast").initial_guess, preset("fast").initial_guess]
    assert [c[1] for c in straight_lines] == [0.002] * 4 + [0.006, 0.002]
    assert straight_lines[5][2] == 2 * preset("fast").adam_steps
    for attempt in result.attempts[:-1]:
        assert not attempt.feasible
        assert "circle 0" in attempt.verdict and "inside" in attempt.verdict
    assert result.attempts[-1].feasible and result.feasible
    assert result.plan.meta.planner == "ipopt"
    # The polish is verified against the true radius, not its margin.
    assert result.report.worst("obstacle").value > 0


def test_without_a_feasible_attempt_the_best_plan_comes_back_marked(straight_lines):
    result = plan_auto(_one_obstacle(), AutoOptions(ipopt=False))
    assert not result.feasible
    assert result.plan.meta.metrics["feasible"] is False
    failure = result.report.failures[0]
    assert failure.kind == "obstacle" and failure.obstacle == 0 and failure.value < 0
    assert len(result.attempts) == 6 and not any(a.feasible for a in result.attempts)


def test_the_time_limit_skips_the_remaining_rungs(straight_lines):
    result = plan_auto(_one_obstacle(), AutoOptions(ipopt=False, time_limit=1e-3))
    assert len(straight_lines) == 1
    assert all(a.verdict.startswith("skipped: time limit") for a in result.attempts[1:])
    assert len(result.attempts) == 6


def test_the_network_rungs_leave_the_last_quarter_to_the_ipopt_polish(monkeypatch):
    clock = iter(range(1000))  # every reading of the clock is 1 s later

    def fake(scenario, *, config, fly, **kwargs):
        return _judged(cubic_plan(scenario, 401), scenario, fly)

    monkeypatch.setattr(auto, "plan_scenario", fake)
    monkeypatch.setattr(auto.time, "perf_counter", lambda: float(next(clock)))
    ran = []
    monkeypatch.setattr(auto, "_run_rung", lambda rung, *a: ran.append(rung.method) or
                        fake(_one_obstacle(), config=rung.config or preset("fast"), fly=False))
    result = plan_auto(_one_obstacle(), AutoOptions(time_limit=20.0, fly=False))
    skipped = [a for a in result.attempts if a.verdict.startswith("skipped")]
    assert ran[-1] == "ipopt" and "ipopt" not in [a.method for a in skipped]
    assert skipped and all("15 s" in a.verdict for a in skipped)  # 3/4 of the 20 s


def test_without_the_ladder_the_first_verdict_is_final(straight_lines):
    result = plan_auto(_one_obstacle(), AutoOptions(ladder=False))
    assert len(result.attempts) == 1 and not result.feasible


def test_a_rung_that_raises_is_recorded_and_the_ladder_goes_on(monkeypatch):
    def fails(scenario, *, config, fly, **kwargs):
        if config.initial_guess == "routes":
            return _judged(cubic_plan(scenario, 401), scenario, fly)
        raise ValueError("no grid path for drone 0")

    monkeypatch.setattr(auto, "plan_scenario", fails)
    result = plan_auto(parallel_lanes(1), AutoOptions(ipopt=False))
    assert result.feasible
    assert result.attempts[0].verdict == "failed: no grid path for drone 0"
    assert result.attempts[1].rung == "initial guess routes" and result.attempts[1].feasible


@pytest.mark.parametrize("room", [[[-0.6, 0.6]] * 3, None])
def test_grid_routes_are_a_rung_only_in_a_2d_room(straight_lines, room):
    s = Scenario(name="cube", dim=3, horizon=10.0, drag=0.0, radius=0.05,
                 room=room, starts=[[-0.5, 0.0, 0.0]], goals=[[0.5, 0.0, 0.0]],
                 obstacles=[Box(low=[-0.1, -0.1, -0.1], high=[0.1, 0.13, 0.1])])
    result = plan_auto(s, AutoOptions(ipopt=False))
    rungs = [a.rung for a in result.attempts]
    assert "initial guess routes" not in rungs
    assert rungs[0] == "chosen preset" and result.attempts[0].preset == "fast-swarm3d"
    assert not result.feasible


@pytest.mark.parametrize("bad, match", [
    ({"margin": -1.0}, "`margin`"), ({"time_limit": 0.0}, "`time_limit`"),
    ({"seed": -1}, "`seed`"), ({"n_times": 2}, "`n_times`"),
    ({"preset": "fastest"}, "`preset` must be one of"), ({"fly": 1}, "`fly`"),
])
def test_bad_options_are_refused(bad, match):
    with pytest.raises((ValueError, TypeError), match=match):
        AutoOptions(**bad)


def test_the_plan_is_checked_against_the_true_radius():
    """A plan made with a margin is still verified and flown at the scenario's radius."""
    scenario = parallel_lanes(2)
    plan = cubic_plan(scenario, 401)
    flight = fly_plan(plan, scenario)
    assert flight["success"] and flight["collision_steps"] == 0
    assert np.isfinite(flight["terminal_error"]) and flight["terminal_error"] < 1e-4
