"""Controls discretised for the environment: replay holds exactly what flies the plan."""

from __future__ import annotations

import numpy as np
import pytest
from plan_helpers import cubic_plan, parallel_lanes

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy, rollout
from planners.policies.feedforward import tracked_controls
from planners.policies.replay import PlanReplayPolicy
from planners.policies.tracking import PlanTrackingPolicy
from tsymp_env.env import DroneSwarmEnv


def _flown(policy, scenario, **env_kwargs):
    env = DroneSwarmEnv(scenario, **env_kwargs)
    policy.bind(env)
    try:
        return rollout(policy, env, seed=0)
    finally:
        env.close()


@pytest.mark.parametrize("drag", [0.5, 2.0])
def test_tracked_replay_flies_exactly_what_tracking_flies(drag):
    """Open-loop replay of the tracked controls reproduces the tracker's own flight."""
    scenario = parallel_lanes(2, drag=drag)
    plan = cubic_plan(scenario, 401)
    tracked = _flown(PlanTrackingPolicy(plan), scenario)
    replayed = _flown(PlanReplayPolicy(plan), scenario)
    np.testing.assert_allclose(replayed.positions, tracked.positions, atol=1e-6)
    np.testing.assert_allclose(replayed.controls, tracked.controls, atol=1e-6)


def test_tracked_controls_follow_the_env_step_and_substeps():
    scenario = parallel_lanes(3, drag=1.0)
    plan = cubic_plan(scenario, 401)
    u = tracked_controls(plan, scenario, dt=scenario.horizon / 50, n_substeps=2)
    assert u.shape == (50, 3, 2)
    assert np.all(np.abs(u) <= scenario.max_acceleration)
    policy = PlanReplayPolicy(plan)
    policy.bind(DroneSwarmEnv(scenario, dt=scenario.horizon / 50, n_substeps=2))
    np.testing.assert_allclose(policy.reference.controls, u)


def test_tracked_replay_has_less_drift_than_the_sampled_control():
    """With drag the sampled control drifts open loop; the tracked one flies the plan."""
    scenario = parallel_lanes(2, drag=2.0)
    plan = cubic_plan(scenario, 101)  # a coarse plan: its samples miss the drag's curvature
    config = EvaluationConfig(episodes=1)  # the environment's default step, T / 200
    errors = {ff: evaluate_policy(PlanReplayPolicy(plan, feedforward=ff), scenario,
                                  config)["episodes"][0]["terminal_error"]
              for ff in ("sampled", "tracked")}
    assert errors["tracked"] < 1e-5
    assert errors["tracked"] < errors["sampled"] / 10


def test_replay_of_a_plan_whose_velocities_disagree_flies_its_positions():
    """A plan whose velocities are not its positions' rate (here 0.7 x the rate, as a
    network short of convergence): the replay tracks the spline through the positions
    and flies them; tracking positions and velocities as they are strays between them."""
    scenario = parallel_lanes(2, drag=1.0)
    plan = cubic_plan(scenario, 401)
    slow = plan._replace(velocities=0.7 * plan.velocities)
    flights = {"spline": _flown(PlanReplayPolicy(slow), scenario),  # the replay's default
               "plan": _flown(PlanTrackingPolicy(slow), scenario)}  # = reference "plan"
    strays = {}
    for reference, flown in flights.items():
        k = np.rint(flown.times / plan.times[-1] * (len(plan.times) - 1)).astype(int)
        strays[reference] = float(np.abs(flown.positions - slow.positions[k]).max())
    assert strays["spline"] < 1e-3
    assert strays["plan"] > 10 * strays["spline"]
    with pytest.raises(ValueError, match="`reference` must be one of"):
        tracked_controls(slow, scenario, 0.05, reference="velocities")


def test_unknown_feedforward_is_refused():
    plan = cubic_plan(parallel_lanes(2), 101)
    with pytest.raises(ValueError, match="`feedforward` must be one of"):
        PlanReplayPolicy(plan, feedforward="exact")
