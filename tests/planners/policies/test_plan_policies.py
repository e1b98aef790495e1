"""Plan policies: replay order in dt, tracking under noise, re-planning, refusals, predict."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from needs import needs_extra
from plan_helpers import CubicPlanner, cubic_plan, parallel_lanes

from planners.evaluation.rollout import rollout
from planners.guesses.closed_form import held_control_plan
from planners.policies.lqr import riccati_gains, step_jacobians
from planners.policies.observation import state_from_observation
from planners.policies.reference import resample_plan, spline_plan
from planners.policies.replanning import ReplanningPolicy
from planners.policies.replay import PlanReplayPolicy
from planners.policies.tracking import PlanTrackingPolicy
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.scenario import Circle


def lanes_env(n_agents: int = 3, drag: float = 0.0, max_acceleration: float = 1.0,
              **kwargs) -> DroneSwarmEnv:
    """A fresh environment on parallel lanes (envs of equal shapes share one compiled step)."""
    return DroneSwarmEnv(parallel_lanes(n_agents, drag=drag, max_acceleration=max_acceleration),
                         **kwargs)


def _fly(policy, env, seed=0):
    return rollout(policy, env, seed=seed)


def test_replay_reproduces_the_plan_with_the_order_of_its_sampling():
    scenario = parallel_lanes(3, drag=1.0)
    plan = cubic_plan(scenario, 4001)  # dynamically exact (u = w'' + k v|v|)
    errors = {"midpoint": [], "average": [], "start": []}
    for n in (25, 50, 100):
        env = lanes_env(3, 1.0, dt=scenario.horizon / n)
        exact = cubic_plan(scenario, n + 1).positions  # the plan at the step times
        for sampling, errs in errors.items():
            flown = _fly(PlanReplayPolicy(plan, env, sampling=sampling, feedforward="sampled"), env)
            errs.append(np.abs(flown.positions - exact).max())
    order = {s: np.log2(np.array(e[:-1]) / np.array(e[1:])) for s, e in errors.items()}
    assert np.all(order["midpoint"] > 1.8), errors  # second order: error ~ dt^2
    assert np.all(order["average"] > 1.8), errors
    assert np.all(np.abs(order["start"] - 1.0) < 0.2), errors  # first order
    assert errors["midpoint"][-1] < 2e-4


def test_midpoint_replays_a_piecewise_constant_plan_exactly_and_average_does_not():
    env = lanes_env(3)  # dt = T / 200: two steps per plan interval
    plan = held_control_plan(env.scenario, 100)
    final = plan.positions[-1]
    end = {}
    for sampling in ("midpoint", "average"):
        flown = _fly(PlanReplayPolicy(plan, env, sampling=sampling, feedforward="sampled"), env)
        end[sampling] = np.abs(flown.positions[-1] - final).max()
    assert end["midpoint"] < 1e-5 and end["average"] > 100 * end["midpoint"], end


def test_sampling_average_is_exact_for_velocities_without_drag():
    env = lanes_env(3, dt=0.4)
    scenario = env.scenario
    plan = cubic_plan(scenario, 1001)
    flown = _fly(PlanReplayPolicy(plan, env, feedforward="sampled"), env)
    exact = cubic_plan(scenario, 26)
    assert np.abs(flown.velocities - exact.velocities).max() < 1e-5


def test_the_position_spline_of_a_consistent_plan_is_the_plan():
    """A rest-to-rest cubic is its own clamped spline: velocities and controls (with drag)
    come back to rounding, whatever the knot stride."""
    plan = cubic_plan(parallel_lanes(3, drag=0.3), 501)
    for stride in (1, 5):
        again = spline_plan(plan, knot_stride=stride)
        for name in ("positions", "velocities", "controls"):
            np.testing.assert_allclose(getattr(again, name), getattr(plan, name), atol=1e-9)


def test_tracking_the_position_spline_follows_the_checked_positions():
    """Velocities that are not the rate of the positions (a network short of convergence)
    pull the tracker off the checked path; the position spline restores the consistent
    velocities and is tracked to the positions."""
    env = lanes_env(3, drag=0.3, action_noise=0.0)
    plan = cubic_plan(env.scenario, 1001)
    wrong = plan._replace(velocities=plan.velocities * (1 + 0.3 * np.sin(plan.times))[:, None,
                                                                                       None])
    mended = spline_plan(wrong)
    np.testing.assert_allclose(mended.velocities, plan.velocities, atol=1e-9)
    error = {}
    for name, policy in (("wrong", PlanTrackingPolicy(wrong, env)),
                         ("mended", PlanTrackingPolicy(mended, env)),
                         ("reference", PlanTrackingPolicy(wrong, env, reference="spline"))):
        flown = _fly(policy, env)
        planned = resample_plan(plan, env.dt, env.max_steps).positions
        error[name] = np.abs(flown.positions - planned).max()
    assert error["mended"] < 1e-4 < 1e-2 < error["wrong"], error
    assert error["reference"] == error["mended"]  # the option is the spline, nothing else


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tracking_keeps_terminal_error_ten_times_below_replay_under_noise(seed):
    env = lanes_env(3, action_noise=0.02)
    scenario = env.scenario
    plan = cubic_plan(scenario, 2001)
    errs = {}
    for name, policy in (("replay", PlanReplayPolicy(plan, env)),
                         ("track", PlanTrackingPolicy(plan, env))):
        flown = _fly(policy, env, seed)
        errs[name] = np.linalg.norm(flown.positions[-1] - scenario.goals, axis=-1).max()
    assert errs["track"] < 0.1 * errs["replay"], errs
    assert errs["track"] < 5e-3


def test_tracking_with_drag_keeps_clear_of_obstacles_beside_the_lanes(seed=0):
    """k = 1.5, noise and wind; circles of radius 0.05 at (0, +-0.2), 0.03 from the lanes
    at y = +-0.3 (drone radius 0.02): tracking stays clear and lands, replay drifts."""
    circles = (Circle(center=[0.0, 0.2], radius=0.05), Circle(center=[0.0, -0.2], radius=0.05))
    scenario = parallel_lanes(2, drag=1.5).replace(obstacles=circles)
    env = DroneSwarmEnv(scenario, action_noise=0.03, wind=[0.0, -0.01])
    plan = cubic_plan(scenario, 2001)  # dynamically exact with drag
    flights = {name: _fly(policy, env, seed) for name, policy in (
        ("replay", PlanReplayPolicy(plan, env)), ("track", PlanTrackingPolicy(plan, env)))}
    w = flights["track"].positions
    clearance = (np.abs(w[..., 1][..., None] - np.array([0.2, -0.2]))  # |dy| to each centre
                 .min(-1) - 0.05 - 0.02)  # a lower bound of the distance less the radii
    assert clearance.min() > 0.02
    err = {k: np.linalg.norm(f.positions[-1] - scenario.goals, axis=-1).max()
           for k, f in flights.items()}
    assert err["track"] < 5e-3 and err["track"] < 0.1 * err["replay"], err


def test_tracking_is_deterministic_for_equal_seeds():
    env = lanes_env(3, action_noise=0.02, start_jitter=0.01)
    policy = PlanTrackingPolicy(cubic_plan(env.scenario, 501), env)
    a, b = _fly(policy, env, 7), _fly(policy, env, 7)
    np.testing.assert_array_equal(a.positions, b.positions)


def test_tracking_gains_converge_to_the_infinite_horizon_dare():
    # Drag-free, so A and B are constant: the first gain of a long horizon is the DARE's.
    dt, n = 0.05, 600
    w = np.zeros((n, 1, 2))
    A, B = step_jacobians(w, w, w, dt, 0.0)
    Q, R = np.diag([3.0, 3.0, 0.5, 0.5]), 0.7 * np.eye(2)
    K = riccati_gains(A, B, Q, R, np.zeros((4, 4)))
    P = scipy.linalg.solve_discrete_are(A[0, 0], B[0, 0], Q, R)
    K_dare = np.linalg.solve(R + B[0, 0].T @ P @ B[0, 0], B[0, 0].T @ P @ A[0, 0])
    np.testing.assert_allclose(K[0, 0], K_dare, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(A[0, 0], [[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0],
                                         [0, 0, 0, 1]], atol=1e-6)


def test_tracking_gains_are_per_agent_blocks_for_a_hundred_drones():
    from tsymp_env.builtins import make_scenario

    scenario = make_scenario("swarm3d")
    policy = PlanTrackingPolicy(cubic_plan(scenario, 201))
    assert policy.gains.shape == (200, 100, 3, 6)
    assert np.all(np.isfinite(policy.gains))


def test_replanning_runs_end_to_end_and_threads_the_warm_start():
    env = lanes_env(3, action_noise=0.02, wind=[0.01, -0.005])
    scenario = env.scenario
    planner = CubicPlanner()
    policy = ReplanningPolicy(planner, plan=cubic_plan(scenario, 501), env=env, every=50,
                              warm_start=0)
    flown = _fly(policy, env, 3)
    assert policy.stats["replans"] == 3 and planner.calls == 3  # steps 50, 100, 150
    assert policy.warm_start == 3  # each call's warm start fed to the next
    assert np.linalg.norm(flown.positions[-1] - scenario.goals, axis=-1).max() < 5e-3
    _fly(policy, env, 3)  # a new episode starts from the first plan again
    assert policy.stats["replans"] == 3 and planner.calls == 6


def test_replanning_on_error_threshold_and_without_a_first_plan():
    env = lanes_env(3, wind=[0.05, 0.0])
    policy = ReplanningPolicy(CubicPlanner(), env=env, every=1000, error_threshold=1e-3)
    _fly(policy, env)
    assert policy.stats["replans"] >= 2  # the first plan plus at least one on error


def test_replanning_keeps_its_plan_when_the_state_overlaps():
    class Overlapping(CubicPlanner):
        def plan(self, scenario, warm_start=None):
            raise ValueError("planner failed")

    env = lanes_env(3)
    scenario = env.scenario
    policy = ReplanningPolicy(Overlapping(), plan=cubic_plan(scenario, 501), env=env, every=60)
    flown = _fly(policy, env)
    assert policy.stats["replan_failures"] == 3 and policy.stats["replans"] == 0
    assert "planner failed" in policy.stats["failures"][0]
    assert np.linalg.norm(flown.positions[-1] - scenario.goals, axis=-1).max() < 1e-4


@pytest.mark.parametrize("change, match", [
    (lambda s: parallel_lanes(3), "number of agents"),
    (lambda s: s.replace(horizon=8.0), "horizon"),
    (lambda s: s.replace(drag=1.0), "drag"),
    (lambda s: s.replace(radius=0.03), "radius"),
    (lambda s: s.replace(room=None), "room"),
    (lambda s: s.replace(obstacles=(Circle(center=[0.0, 0.0], radius=0.05),)), "obstacle"),
    (lambda s: s.replace(goals=s.goals + 0.01), "goals"),
])
@pytest.mark.parametrize("cls", [PlanReplayPolicy, PlanTrackingPolicy])
def test_mismatched_plan_and_environment_raise(change, match, cls):
    scenario = parallel_lanes(2)
    plan = cubic_plan(scenario, 101)
    env = DroneSwarmEnv(change(scenario))
    with pytest.raises(ValueError, match=f"plan does not match the environment: .*{match}"):
        cls(plan, env)
    with pytest.raises(ValueError, match=match):
        cls(plan).bind(env)


def test_mismatched_dimension_raises():
    from tsymp_env.scenario import Scenario

    flat = parallel_lanes(2)
    lifted = Scenario(name="lanes_3d", dim=3, horizon=10.0, radius=0.02,
                      starts=np.c_[flat.starts, [0.0, 0.0]], goals=np.c_[flat.goals, [0.0, 0.0]])
    with pytest.raises(ValueError, match="the dimension is 3 in the plan .* but 2"):
        ReplanningPolicy(CubicPlanner(), plan=cubic_plan(lifted, 11), env=DroneSwarmEnv(flat))


def test_a_margin_plan_fits_the_true_radius_environment():
    scenario = parallel_lanes(2)
    plan = cubic_plan(scenario.replace(radius=0.025), 101, margin=0.005)
    env = DroneSwarmEnv(scenario)
    policy = PlanTrackingPolicy(plan, env)  # radius 0.02 + margin 0.005: accepted
    flown = _fly(policy, env)
    assert np.linalg.norm(flown.positions[-1] - scenario.goals, axis=-1).max() < 1e-3
    # ... but not in an environment whose radius differs from both
    with pytest.raises(ValueError, match="radius"):
        PlanTrackingPolicy(plan, DroneSwarmEnv(scenario.replace(radius=0.015)))


@pytest.mark.parametrize("cls", [PlanReplayPolicy, PlanTrackingPolicy])
def test_predict_and_dict_call_agree(cls):
    env = lanes_env(3, max_acceleration=2.5, action_noise=0.02)  # predict: u / 2.5
    scenario = env.scenario
    policy = cls(cubic_plan(scenario, 501), env)
    obs, _ = env.reset(seed=1)
    for _ in range(30):
        actions = policy(obs)
        flat = np.concatenate([obs[a] for a in env.agents])
        joint, state = policy.predict(flat)
        assert state is None and joint.dtype == np.float32 and joint.shape == (6,)
        expected = np.concatenate([actions[a] for a in env.agents]) / 2.5
        np.testing.assert_allclose(joint, expected, rtol=1e-6, atol=1e-7)
        batched, _ = policy.predict(np.stack([flat, flat]))
        np.testing.assert_allclose(batched, np.stack([joint, joint]))
        obs = env.step(actions)[0]


def test_actions_are_clipped_to_the_bound():
    scenario = parallel_lanes(2, max_acceleration=0.05)
    env = DroneSwarmEnv(scenario, start_jitter=0.05)
    policy = PlanTrackingPolicy(cubic_plan(scenario, 501), env)
    obs, _ = env.reset(seed=0)
    u = np.stack(list(policy(obs).values()))
    assert np.abs(u).max() <= 0.05 and np.isclose(np.abs(u).max(), 0.05)


def test_state_from_observation_reads_positions_velocities_and_time():
    env = lanes_env(3, action_noise=0.02)
    obs, _ = env.reset(seed=0)
    for _ in range(7):
        obs = env.step({a: np.full(2, 0.3, np.float32) for a in env.agents})[0]
    w, v, t = state_from_observation(obs, 3, 2, env.scenario.horizon)
    np.testing.assert_allclose(w, env.positions, atol=1e-6)
    np.testing.assert_allclose(v, env.velocities, atol=1e-6)
    assert abs(t - 7 * env.dt) < 1e-5


@pytest.mark.parametrize("kwargs, match", [
    ({"sampling": "end"}, "`sampling` must be one of"),
    ({"dt": -1.0}, "`dt` must be a finite number > 0"),
])
def test_bad_replay_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlanReplayPolicy(cubic_plan(parallel_lanes(2), 101), **kwargs)


@pytest.mark.parametrize("kwargs, match", [
    ({"q_position": 0.0}, "`q_position` must be a finite number > 0"),
    ({"r": float("nan")}, "`r` must be a finite number > 0, got nan"),
    ({"terminal_scale": -1.0}, "`terminal_scale` must be a finite number >= 0"),
    ({"n_substeps": 0}, "`n_substeps` must be an int >= 1"),
    ({"reference": "positions"}, "`reference` must be one of"),
])
def test_bad_tracking_options_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlanTrackingPolicy(cubic_plan(parallel_lanes(2), 101), **kwargs)


@pytest.mark.parametrize("kwargs, error, match", [
    ({"every": 0}, ValueError, "`every` must be an int >= 1"),
    ({"error_threshold": -1.0}, ValueError, "`error_threshold` must be > 0"),
    ({"min_remaining_steps": 0}, ValueError, "`min_remaining_steps` must be an int >= 1"),
    ({"gain": 1.0}, ValueError, "unknown tracking option"),
])
def test_bad_replanning_options_raise(kwargs, error, match):
    with pytest.raises(error, match=match):
        ReplanningPolicy(CubicPlanner(), plan=cubic_plan(parallel_lanes(2), 101), **kwargs)


def test_replanning_needs_a_planner_and_a_problem():
    with pytest.raises(TypeError, match="`planner` must have a `plan"):
        ReplanningPolicy(object())
    with pytest.raises(ValueError, match="give a `plan`, a `scenario` or an `env`"):
        ReplanningPolicy(CubicPlanner())


def test_bad_observations_raise():
    with pytest.raises(ValueError, match="at least 7 entries"):
        state_from_observation({"drone_0": np.zeros(3)}, 2, 2, 10.0)
    with pytest.raises(KeyError, match="unknown agent 'drone_5'"):
        state_from_observation({"drone_5": np.zeros(26)}, 2, 2, 10.0)
    with pytest.raises(ValueError, match="n_agents \\* obs_dim"):
        state_from_observation(np.zeros(27), 2, 2, 10.0)


def test_resample_refuses_a_grid_outside_the_plan():
    plan = cubic_plan(parallel_lanes(2), 101)
    with pytest.raises(ValueError, match="leaves the plan's time span"):
        resample_plan(plan, 0.1, 150)


def test_replanning_rejects_unconverged_and_colliding_plans():
    scenario = parallel_lanes(3)

    class Bad(CubicPlanner):
        def __init__(self, kind):
            super().__init__()
            self.kind = kind

        def plan(self, scenario, warm_start=None):
            plan, warm = super().plan(scenario, warm_start)
            if self.kind == "unconverged":
                plan = plan._replace(meta=plan.meta.replace(
                    metrics={"converged": False, "status": "Infeasible"}))
            else:  # every drone flies to the first drone's goal
                plan = plan._replace(positions=np.broadcast_to(
                    plan.positions[:, :1], plan.positions.shape).copy())
            return plan, warm

    env = lanes_env(3)
    for kind, match in (("unconverged", "did not converge"), ("colliding", "least clearance")):
        policy = ReplanningPolicy(Bad(kind), plan=cubic_plan(scenario, 501), env=env, every=80)
        flown = _fly(policy, env)
        assert policy.stats["replan_rejected"] == 2 and policy.stats["replans"] == 0
        assert match in policy.stats["failures"][0]
        assert np.linalg.norm(flown.positions[-1] - scenario.goals, axis=-1).max() < 1e-4


def test_replanning_with_the_ipopt_baseline_end_to_end():
    needs_extra("casadi", "ipopt")
    from planners.policies.replanners import make_replanner

    env = lanes_env(3, action_noise=0.02, wind=[0.01, -0.005])
    plan = cubic_plan(env.scenario, 501, margin=0.005)
    planner, warm = make_replanner("ipopt", plan, n_intervals=20, time_limit=10.0)
    policy = ReplanningPolicy(planner, plan=plan, warm_start=warm, env=env, every=70)
    flown = _fly(policy, env, 2)
    assert policy.stats["replans"] == 2, policy.stats  # steps 70 and 140
    assert np.linalg.norm(flown.positions[-1] - env.scenario.goals, axis=-1).max() < 5e-3


def test_tsympocnet_replanner_uses_a_small_budget_at_the_final_penalty():
    from planners.policies.replanners import make_replanner

    plan = cubic_plan(parallel_lanes(2), 101, margin=0.004)
    plan = plan._replace(meta=plan.meta.replace(planner="tsympocnet", config={}, eps=2e-6,
                                                l=5e-4))
    from planners.policies.replanners import (
        REPLAN_EPS_SCALE,
        REPLAN_LATENCY_BUDGET,
        REPLAN_MARGIN,
    )

    planner, warm = make_replanner("tsympocnet", plan, steps=40, params="PARAMS")
    assert warm == "PARAMS" and planner.margin == REPLAN_MARGIN > 0.004  # the larger
    assert planner.latency_budget == REPLAN_LATENCY_BUDGET and planner.budget_steps is None
    assert make_replanner("tsympocnet", plan, latency_budget=None)[0].latency_budget is None
    assert make_replanner("tsympocnet", plan, margin=0.002)[0].margin == 0.002
    wide = plan._replace(meta=plan.meta.replace(margin=0.02))
    assert make_replanner("tsympocnet", wide)[0].margin == 0.02  # the plan's, when larger
    with pytest.raises(ValueError, match="`margin` must be"):
        make_replanner("tsympocnet", plan, margin=-0.01)
    c = planner.config
    assert (c.stages, c.adam_steps, c.lbfgs_steps, c.warmup) == (1, 40, 0, False)
    assert (c.eps0, c.l0) == (pytest.approx(2e-6 * REPLAN_EPS_SCALE), 5e-4)  # eps scaled up
    with pytest.raises(ValueError, match="`kind` must be one of"):
        make_replanner("rrt", plan)
    with pytest.raises(ValueError, match="`steps` must be an int >= 1"):
        make_replanner("tsympocnet", plan, steps=0)


def test_tsympocnet_replanner_of_a_foreign_plan_starts_from_the_scenario_default():
    from planners.policies.replanners import make_replanner
    from planners.tsympocnet.presets import default_preset, preset
    from tsymp_env.builtins import make_scenario

    for n_agents in (8, 64):
        scenario = make_scenario("room_swap", n_agents=n_agents)
        plan = cubic_plan(scenario, 101)  # planner "cubic": no network config to reuse
        planner, _ = make_replanner("tsympocnet", plan, steps=40)
        expected = preset(default_preset(scenario))
        assert planner.config.penalty == expected.penalty
        assert planner.config.initial_guess == expected.initial_guess
    assert planner.config.penalty == "sum"  # 64 drones: fast-large


@pytest.mark.slow
def test_replanning_with_tsympocnet_end_to_end():
    from planners.pipeline import plan_scenario
    from planners.policies.replanners import make_replanner
    from planners.tsympocnet.presets import preset

    env = lanes_env(2, action_noise=0.02)
    config = preset("fast").replace(stages=1, adam_steps=100, lbfgs_steps=0, chunk=50)
    first = plan_scenario(env.scenario, config=config, margin=0.005)
    planner, warm = make_replanner("tsympocnet", first.plan, steps=50, params=first.params)
    policy = ReplanningPolicy(planner, plan=first.plan, warm_start=warm, env=env, every=100)
    flown = _fly(policy, env, 0)
    assert policy.stats["replans"] == 1, policy.stats
    assert np.linalg.norm(flown.positions[-1] - env.scenario.goals, axis=-1).max() < 5e-3
