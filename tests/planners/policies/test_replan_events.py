"""The re-planning policy reacts to the world's events (env.world()): obstacle, goal, failure."""

from __future__ import annotations

import numpy as np
import pytest
from plan_helpers import RecordingCubic, cubic_plan, parallel_lanes

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy, rollout
from planners.policies.network_replanner import TSympOCNetReplanner
from planners.policies.replanning import ReplanningPolicy
from planners.policies.replay import PlanReplayPolicy
from planners.tsympocnet.presets import preset
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.events import AddObstacle, Disable, SetGoal
from tsymp_env.scenario import Circle

pytestmark = pytest.mark.usefixtures("jax_compile_cache")


def _env(*events, **options):
    return DroneSwarmEnv(parallel_lanes(2), events=events, **options)


def test_a_goal_change_is_replanned_at_once_and_reached():
    goal = [0.3, 0.1]
    event = SetGoal(time=5.0, agent=1, goal=goal)
    scenario = parallel_lanes(2)
    config = EvaluationConfig(episodes=2, action_noise=0.005, events=(event,))
    planner = RecordingCubic()
    policy = ReplanningPolicy(planner, plan=cubic_plan(scenario, 501), every=1000, latency=0.0)
    replanned = evaluate_policy(policy, scenario, config)
    replayed = evaluate_policy(PlanReplayPolicy(cubic_plan(scenario, 501)), scenario, config)
    assert policy.stats["event_replans"] == 1 and policy.stats["replan_steps"] == [100]
    np.testing.assert_allclose(planner.scenarios[-1].goals[1], goal)
    assert planner.scenarios[-1].horizon == pytest.approx(5.0)
    assert replanned["aggregate"]["success_rate"] == 1.0
    assert replanned["aggregate"]["terminal_error"]["max"] < 0.01
    assert replayed["aggregate"]["success_rate"] == 0.0
    assert replayed["aggregate"]["terminal_error"]["min"] > 0.2  # the old goal: 0.22 away


def test_a_disabled_drone_gets_zero_controls_and_leaves_the_replans():
    env = _env(Disable(time=3.0, agent=0))
    planner = RecordingCubic()
    policy = ReplanningPolicy(planner, plan=cubic_plan(env.scenario, 501), env=env, every=1000,
                              latency=0.0)
    flown = rollout(policy, env, seed=0)
    assert policy.stats["event_replans"] == 1
    sub = planner.scenarios[-1]
    assert sub.n_agents == 1 and len(sub.obstacles) == 1  # drone 1 only; drone 0 a circle
    np.testing.assert_allclose(sub.obstacles[0].center, flown.positions[60, 0], atol=1e-9)
    assert not policy.live[0] and policy.live[1]
    u = policy.act(flown.positions[70], flown.velocities[70], 70 * env.dt)
    assert np.all(u[0] == 0.0) and np.any(u[1] != 0.0)
    np.testing.assert_allclose(flown.positions[-1, 1], env.scenario.goals[1], atol=1e-3)
    np.testing.assert_allclose(flown.positions[60:, 0], flown.positions[60:61, 0].repeat(
        len(flown.positions) - 60, 0), atol=1e-12)  # it stopped where it failed


def test_no_event_no_replan_and_unbound_policies_read_the_observations():
    env = _env()
    planner = RecordingCubic()
    policy = ReplanningPolicy(planner, plan=cubic_plan(env.scenario, 501), env=env, every=1000,
                              latency=0.0)
    rollout(policy, env, seed=0)
    assert policy.stats["replans"] == 0 and planner.calls == 0


@pytest.mark.slow
@pytest.mark.slow_ci
def test_replanning_avoids_an_obstacle_that_replay_hits():
    obstacle = Circle(center=[0.0, -0.27], radius=0.04)  # on drone 0's lane, a little above it
    event = AddObstacle(time=10.0 / 3.0, obstacle=obstacle)
    env = _env(event)
    scenario = env.scenario
    first = cubic_plan(scenario, 501)  # the latent LQR path: the untrained network's plan
    config = preset("fast").replace(hidden=8, n_modules=2, n_times=20, latent_grid=64,
                                    stages=1, adam_steps=150, lbfgs_steps=0, eps0=1e-4,
                                    l0=1e-3)
    planner = TSympOCNetReplanner(scenario, config)
    policy = ReplanningPolicy(planner, plan=first, env=env, every=40, latency=0.0)
    flown = rollout(policy, env, seed=0)
    replay = rollout(PlanReplayPolicy(first), env, seed=0)

    def obstacle_clearance(positions):
        return np.linalg.norm(positions[:, 0] - obstacle.center, axis=-1) - 0.04 - 0.02

    assert policy.stats["event_replans"] == 1 and 67 in policy.stats["replan_steps"]
    assert obstacle_clearance(replay.positions).min() < -0.02  # replay flies through it
    assert obstacle_clearance(flown.positions).min() > 0.0  # the re-planned flight goes round
    np.testing.assert_allclose(flown.positions[-1], scenario.goals, atol=5e-3)


def test_follow_up_replans_start_as_soon_as_the_event_replan_flies():
    event = SetGoal(time=5.0, agent=1, goal=[0.3, 0.1])
    for followups, latency, steps in ((0, 0.0, [100]), (2, 0.0, [100, 101, 102]),
                                      (1, 0.12, [100, 103])):  # 0.12 s: flies 3 steps later
        env = _env(event)
        planner = RecordingCubic()
        policy = ReplanningPolicy(planner, plan=cubic_plan(env.scenario, 501), env=env,
                                  every=1000, latency=latency, followups=followups)
        rollout(policy, env, seed=0)
        assert policy.stats["replan_steps"] == steps
        assert policy.stats["event_replans"] == 1
    with pytest.raises(ValueError, match="followups"):
        ReplanningPolicy(planner, scenario=env.scenario, followups=-1)


class _Nudging(RecordingCubic):
    """The cubic, with drone 0 bent away from the lane by 2.5 cm more at every call."""

    def plan(self, scenario, warm_start=None):
        from planners.policies.reference import path_spline

        plan, warm = super().plan(scenario, warm_start)
        s = plan.times / plan.times[-1]
        positions = np.array(plan.positions)
        positions[:, 0, 1] -= 0.025 * self.calls * np.sin(np.pi * s) ** 2
        w, v, u = path_spline(plan.times, positions, scenario.start_velocities,
                              scenario.goal_velocities, scenario.drag)
        return plan._replace(positions=w, velocities=v, controls=u), warm


@pytest.mark.parametrize("refine_below", [0.0, 0.005, None])
def test_a_replan_flown_through_an_obstacle_is_refined_at_once_until_clear(refine_below):
    """The event's re-plan still touches the pop-up (clearer than the old plan, so it flies);
    with `refine_below` the next re-plans start back to back until one reaches it."""
    event = AddObstacle(time=10.0 / 3.0, obstacle=Circle(center=[0.0, -0.27], radius=0.04))
    env = _env(event)
    policy = ReplanningPolicy(_Nudging(), plan=cubic_plan(env.scenario, 501), env=env,
                              every=1000, latency=0.0, refine_below=refine_below)
    rollout(policy, env, seed=0)
    steps, clear = policy.stats["replan_steps"], policy.stats["replan_clearances"]
    assert clear[0] < 0 and policy.stats["event_replans"] == 1
    if refine_below is None:
        assert steps == [67] and policy.stats["replan_thin"] == 0
    else:
        assert len(steps) >= 2 and steps == list(range(67, 67 + len(steps)))
        assert all(c < refine_below for c in clear[:-1]) and clear[-1] >= refine_below
        assert policy.stats["replan_thin"] == len(steps) - 1
    with pytest.raises(ValueError, match="refine_below"):
        ReplanningPolicy(_Nudging(), scenario=env.scenario, refine_below=float("nan"))
