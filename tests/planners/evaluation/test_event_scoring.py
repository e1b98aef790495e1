"""Scoring with events: collisions against the world as it was, terminal errors against the
goals current at T, disabled drones neither successes nor collisions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planners.evaluation.rollout import (
    EvaluationConfig,
    evaluate_policy,
    make_env,
    rollout,
    score_rollout,
    write_evaluation,
)
from tsymp_env import AddObstacle, Circle, Disable, Scenario, SetGoal

DT = 0.1


def lanes() -> Scenario:
    """Two drones on parallel lanes (y = 0 and y = 0.5) in a 2 x 2 room, T = 2."""
    return Scenario(name="lanes", dim=2, horizon=2.0, radius=0.02, room=[[-1, 1], [-1, 1]],
                    starts=[[-0.5, 0.0], [-0.5, 0.5]], goals=[[0.5, 0.0], [0.5, 0.5]])


def push_drone_0(obs):
    """Drone 0 accelerates along +x at 0.5 (reaching x = 0.5 at T); the others hold still."""
    return {a: np.array([0.5, 0.0] if a == "drone_0" else [0.0, 0.0]) for a in obs}


def stay(obs):
    return {a: np.zeros(2) for a in obs}


class Stay:
    """The same as `stay` through SB3's predict (for the Gymnasium view)."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros(4, np.float32), state


def config(events, **kwargs):
    return EvaluationConfig(episodes=1, dt=DT, events=tuple(events), **kwargs)


def fly(policy, events, view="parallel"):
    cfg = config(events, view=view)
    env = make_env(lanes(), cfg)
    flown = rollout(policy, env, seed=0, view=view)
    return flown, score_rollout(lanes(), flown, cfg.goal_tolerance)


def test_an_appearing_obstacle_counts_from_its_step_on():
    circle = Circle(center=[0.1, 0.0], radius=0.05)  # on drone 0's lane, ahead of it
    flown, scores = fly(push_drone_0, [AddObstacle(time=0.5, obstacle=circle)])
    _, plain = fly(push_drone_0, [])
    # Independently: drone 0's clearance to the circle once it is there (t >= 0.5).
    gap = np.linalg.norm(flown.positions[:, 0] - circle.center, axis=-1) - 0.05 - 0.02
    inside = (gap < 0) & (flown.times >= 0.5 - 1e-9)
    assert inside.sum() > 0 and plain["collision_steps"] == 0
    assert scores["collision_steps"] == inside.sum()
    assert scores["min_clearance"] == pytest.approx(gap[flown.times >= 0.5 - 1e-9].min(),
                                                    abs=1e-5)
    assert not scores["success"] and scores["events_fired"] == 1
    assert plain["min_clearance"] > 0.4  # without the event: only the walls


def test_terminal_error_uses_the_goals_current_at_T():
    starts = lanes().starts
    home = [SetGoal(time=1.0, agent=i, goal=starts[i]) for i in range(2)]
    flown, scores = fly(stay, home)  # the drones never move: each ends at its new goal
    _, plain = fly(stay, [])
    assert plain["terminal_error"] == pytest.approx(1.0) and not plain["success"]
    assert scores["terminal_error"] == pytest.approx(0.0, abs=1e-7)
    assert scores["success"] and scores["collision_steps"] == 0
    np.testing.assert_array_equal(flown.goals, starts)


def test_a_disabled_drone_is_neither_a_success_nor_a_collision():
    s = lanes()
    events = [SetGoal(time=0.0, agent=0, goal=s.starts[0]), Disable(time=0.3, agent=1)]
    _, scores = fly(stay, events)  # drone 1 fails far from its goal; drone 0 is home
    assert scores["success"] and scores["disabled"] == 1
    assert scores["terminal_error"] == pytest.approx(0.0, abs=1e-7)


def test_a_drone_flying_into_a_disabled_drone_collides_and_only_it_counts():
    wreck = Disable(time=0.0, agent=1)

    def into_wreck(obs):  # drone 0 climbs from y = 0 through drone 1 at y = 0.5 (y(T) = 0.6)
        return {a: np.array([0.0, 0.3]) for a in obs}

    flown, scores = fly(into_wreck, [wreck])
    gap = np.linalg.norm(flown.positions[:, 0] - flown.positions[:, 1], axis=-1) - 0.04
    assert (gap < 0).sum() > 0
    assert scores["collision_steps"] == (gap < 0).sum()  # drone 1's own samples excluded
    assert np.all(np.isnan(flown.clearance[:, 1]))
    assert not scores["success"]


def test_both_views_score_events_alike():
    events = [AddObstacle(time=0.5, obstacle=Circle(center=[0.0, -0.3], radius=0.05)),
              SetGoal(time=1.0, agent=0, goal=[-0.5, 0.0]), Disable(time=1.5, agent=1)]
    _, par = fly(stay, events)
    _, gym = fly(Stay(), events, view="gym")
    keys = ("collision_steps", "min_clearance", "terminal_error", "success", "disabled",
            "events_fired")
    assert {k: par[k] for k in keys} == pytest.approx({k: gym[k] for k in keys})


def test_the_report_records_the_events_and_writes_json(tmp_path):
    events = (Disable(time=1.0, agent=1),)
    report = evaluate_policy(stay, lanes(), config(events))
    assert report["config"]["events"] == [{"time": 1.0, "type": "disable", "agent": 1}]
    path = write_evaluation(report, tmp_path)
    assert json.loads(open(path).read())["episodes"][0]["disabled"] == 1


def test_bad_events_in_the_config_are_refused():
    with pytest.raises(TypeError, match="`events` must be a sequence of events"):
        EvaluationConfig(events="events.json")
    with pytest.raises(TypeError, match=r"`events\[0\]` must be an AddObstacle"):
        EvaluationConfig(events=(3,))
    with pytest.raises(ValueError, match=r"`events\[0\].agent` \(Disable\) must be a drone"):
        evaluate_policy(stay, lanes(), config([Disable(time=1.0, agent=7)]))
