"""Detours: grid routes for the drones a pop-up obstacle blocks (planners.policies.detour)."""

from __future__ import annotations

import numpy as np
import pytest
from plan_helpers import RecordingCubic, cubic_plan, parallel_lanes
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import CubicHermiteSpline

from planners.evaluation.rollout import rollout
from planners.policies.detour import RouteDetour
from planners.policies.replanning import ReplanningPolicy
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.events import AddObstacle
from tsymp_env.geometry import static_clearances
from tsymp_env.scenario import Circle

OBSTACLE = Circle(center=[0.0, -0.3], radius=0.05)  # on drone 0's lane, half way


def _world_now(t: float = 10.0 / 3.0):
    """The lanes' re-plan scenario at time t with the pop-up obstacle, and the cubic
    plan's remaining path (times from 0, positions)."""
    scenario = parallel_lanes(2)
    plan = cubic_plan(scenario, 501)
    k = int(np.searchsorted(plan.times, t))
    sub = scenario.replace(starts=plan.positions[k], start_velocities=plan.velocities[k],
                           horizon=scenario.horizon - plan.times[k], obstacles=(OBSTACLE,))
    return sub, plan.times[k:] - plan.times[k], plan.positions[k:], plan.velocities[k:]


def test_nothing_blocked_no_detour_and_no_room_no_detour():
    sub, times, positions, velocities = _world_now()
    detour = RouteDetour()
    assert detour.plan(sub.replace(obstacles=()), times, positions, velocities) is None
    assert detour.plan(sub.replace(room=None), times, positions, velocities) is None
    with pytest.raises(ValueError, match="`positions` must have shape"):
        detour.plan(sub, times, positions[:, :1], velocities)


def test_the_blocked_drone_is_routed_round_and_the_other_keeps_its_path():
    sub, times, positions, velocities = _world_now()
    detour = RouteDetour(margin=0.005)
    np.testing.assert_array_equal(detour.blocked(sub, positions), [True, False])
    plan = detour.plan(sub, times, positions, velocities)
    assert plan.meta.planner == "detour" and plan.times[-1] == pytest.approx(sub.horizon)
    w = plan.positions
    np.testing.assert_allclose(w[0], sub.starts, atol=1e-12)
    np.testing.assert_allclose(w[-1], sub.goals, atol=1e-12)
    np.testing.assert_allclose(plan.velocities[0], sub.start_velocities, atol=1e-9)
    np.testing.assert_allclose(plan.velocities[-1], sub.goal_velocities, atol=1e-9)
    # it goes round: clear of the obstacle and the walls at every time, true radius
    clear = np.asarray(static_clearances(w[:, 0], sub.geometry(), sub.radius))
    assert clear.min() > 0.0
    # drone 1 flies its own path on, as it was planned
    kept = CubicHermiteSpline(times, positions[:, 1], velocities[:, 1])(plan.times)
    np.testing.assert_allclose(w[:, 1], kept, atol=1e-9)
    # what flies is one dynamically consistent path (no drag here): the controls integrate
    # to the velocities and the velocities to the positions, exactly for a cubic between
    # grid points (the trapezoid rule, and for the positions its end correction)
    v, u = plan.velocities, plan.controls
    np.testing.assert_allclose(v[0] + cumulative_trapezoid(u, plan.times, axis=0, initial=0),
                               v, atol=1e-9)
    h = np.diff(plan.times)[:, None, None]
    steps = h / 2 * (v[1:] + v[:-1]) + h**2 / 12 * (u[:-1] - u[1:])
    np.testing.assert_allclose(w[0] + np.cumsum(np.concatenate([0 * w[:1], steps]), axis=0), w,
                               atol=1e-9)


def _flight(detour):
    env = DroneSwarmEnv(parallel_lanes(2), events=(AddObstacle(time=10.0 / 3.0,
                                                               obstacle=OBSTACLE),))
    # the cubic planner flies straight through whatever is in the way, as a warm-started
    # re-plan that cannot leave its route does
    policy = ReplanningPolicy(RecordingCubic(), plan=cubic_plan(env.scenario, 501), env=env,
                              every=1000, latency=0.0, detour=detour)
    return policy, rollout(policy, env, seed=0), env.scenario


def test_the_policy_flies_the_detour_where_the_replan_would_collide():
    plain_policy, plain, scenario = _flight(None)
    policy, flown, _ = _flight(RouteDetour())

    def clearance(positions):
        return np.linalg.norm(positions[:, 0] - OBSTACLE.center, axis=-1) - 0.05 - 0.02

    assert plain_policy.stats["detours"] == 0 and clearance(plain.positions).min() < -0.05
    assert policy.stats["event_replans"] == 1 and policy.stats["detours"] == 1
    assert clearance(flown.positions).min() > 0.0
    np.testing.assert_allclose(flown.positions[-1], scenario.goals, atol=5e-3)
    np.testing.assert_allclose(flown.positions[:, 1], plain.positions[:, 1], atol=1e-4)


class _NoRoute:
    def plan(self, scenario, times, positions, velocities):
        raise ValueError("drone 0: no grid path")


def test_a_detour_without_a_route_leaves_the_replan_to_its_checks():
    policy, flown, _ = _flight(_NoRoute())
    assert policy.stats["detours"] == 0 and policy.stats["event_replans"] == 1
    assert any("detour: drone 0: no grid path" in m for m in policy.stats["failures"])
    # the event's re-plan was judged as without a detour: clearer than the current plan, it
    # flew, and since it still collides, more followed at once (refine_below)
    assert policy.stats["replan_steps"][:2] == [67, 68]
    assert policy.stats["replan_thin"] == policy.stats["replans"]


def test_bad_detour_settings_are_refused():
    with pytest.raises(ValueError, match="cell"):
        RouteDetour(cell=0.0)
    with pytest.raises(TypeError, match="detour"):
        ReplanningPolicy(RecordingCubic(), scenario=parallel_lanes(2), detour=object())
