"""Short training runs (seconds) that hold what the slow runs hold: optimality, feasibility
in the environment, the shooting validator and re-planning.

References are independent of the planner: the closed-form rest-to-rest Hermite cubic of
an unconstrained double integrator (k = 0), and clearances recomputed here from positions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from plan_helpers import parallel_lanes

from planners.evaluation.rollout import rollout
from planners.pipeline import plan_scenario
from planners.policies.replanners import make_replanner
from planners.policies.replanning import ReplanningPolicy
from planners.policies.tracking import PlanTrackingPolicy
from planners.problem import ControlProblem
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.loss import tsympocnet_model
from planners.tsympocnet.presets import preset
from planners.tsympocnet.trainer import Trainer
from planners.validation.shooting import validate_by_shooting
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.scenario import Circle, Scenario

# About 80 s on 2 cores: slow, and in the CI subset (they guard optimality and feasibility).
pytestmark = [pytest.mark.usefixtures("jax_compile_cache"), pytest.mark.slow,
              pytest.mark.slow_ci]

FREE = Scenario(name="free", dim=2, horizon=10.0, radius=0.02, starts=[[-0.5, 0.2]],
                goals=[[0.5, -0.3]], start_velocities=[[0.05, 0.0]])
LQR_CONFIG = TSympOCNetConfig(hidden=8, stages=1, adam_steps=300, lbfgs_steps=0, n_times=32,
                              latent_grid=101, chunk=100, learning_rate=3e-3)
# Two lanes past a circle between them (clear by 0.18): walls, a pair and an obstacle.
LANES = parallel_lanes(2).replace(obstacles=(Circle(center=[0.0, 0.0], radius=0.1),))
LANES_CONFIG = preset("fast").replace(hidden=16, stages=1, adam_steps=100, chunk=100,
                                      n_times=32, latent_grid=101)


def hermite(scenario: Scenario, times: np.ndarray) -> np.ndarray:
    """The optimum of min int 1/2|u|^2 for w'' = u with w, v given at both ends (k = 0):
    the cubic Hermite interpolant, positions of shape (len(times), n_agents, dim)."""
    T = scenario.horizon
    tau = (times / T)[:, None, None]
    h00, h10 = 2 * tau**3 - 3 * tau**2 + 1, tau**3 - 2 * tau**2 + tau
    h01, h11 = -2 * tau**3 + 3 * tau**2, tau**3 - tau**2
    return (h00 * scenario.starts + T * h10 * scenario.start_velocities
            + h01 * scenario.goals + T * h11 * scenario.goal_velocities)


@pytest.fixture(scope="module")
def lqr_run():
    """Trained from a network pushed far from the identity (so training must bring it back)."""
    problem = ControlProblem.from_scenario(FREE)
    init = tsympocnet_model(problem, LQR_CONFIG).init(jax.random.PRNGKey(0))
    up = jnp.asarray([30.0, 0.0, 30.0, 0.0])[:, None]  # push the position modules only
    biases = init.mlp.biases[:-1] + (init.mlp.biases[-1] + up,)
    init = init._replace(K=init.K * 30.0, b=init.b + 1.0, mlp=init.mlp._replace(biases=biases))
    model = tsympocnet_model(problem, LQR_CONFIG)
    times = np.linspace(0.0, FREE.horizon, 201)
    latent = Trainer(model, problem, LQR_CONFIG).stage_data(problem, 1.0, 1.0).latent
    w0 = np.asarray(model.trajectory(init, latent, jnp.asarray(times))[0])[:, :2]
    after = plan_scenario(FREE, config=LQR_CONFIG, init_params=init, n_times=201, fly=False)
    return w0[:, None, :], after.plan


def test_training_without_constraints_reaches_the_analytic_lqr_plan(lqr_run):
    before, after = lqr_run
    exact = hermite(FREE, after.times)
    err_before = np.abs(before - exact).max()
    err_after = np.abs(after.positions - exact).max()
    assert err_before > 1e-2
    assert err_after < err_before / 10 and err_after < 2e-3, (err_before, err_after)


def test_a_trained_plan_goes_through_the_shooting_validator(lqr_run):
    """No constraint: the Hamiltonian flow is linear, shooting from the plan's p(0)
    converges, and what it finds is the Hermite cubic, which the plan lies close to."""
    _, plan = lqr_run
    report = validate_by_shooting(plan)
    assert report.converged and report.residual_norm < 1e-6
    assert report.max_position_gap < 2e-3  # the plan is near the true extremal ...
    np.testing.assert_allclose(report.positions, hermite(FREE, plan.times), atol=1e-6)


@pytest.fixture(scope="module")
def lanes_plan():
    return plan_scenario(LANES, config=LANES_CONFIG, seed=0, margin=0.005, n_times=201,
                         fly=False)


def clearances(positions: np.ndarray, scenario: Scenario) -> dict[str, float]:
    """Least clearance over a flight (n_steps, 2, 2) of the lanes: pair, circle, walls."""
    r = scenario.radius
    pair = np.linalg.norm(positions[:, 0] - positions[:, 1], axis=-1) - 2 * r
    circle = np.linalg.norm(positions, axis=-1) - 0.1 - r
    walls = 0.545 - r - np.abs(positions)
    return {"pair": pair.min(), "circle": circle.min(), "walls": walls.min()}


def test_a_short_trained_plan_is_feasible_when_flown_in_the_environment(lanes_plan):
    env = DroneSwarmEnv(LANES, action_noise=0.01)
    flown = rollout(PlanTrackingPolicy(lanes_plan.plan, env), env, seed=0)
    c = clearances(flown.positions, LANES)
    assert min(c.values()) > 0.005, c  # clear by the plan's margin
    assert np.linalg.norm(flown.positions[-1] - LANES.goals, axis=-1).max() < 2e-3
    assert flown.times[-1] == pytest.approx(LANES.horizon)


def test_tsympocnet_replanning_end_to_end(lanes_plan):
    """Through the public API: make_replanner of the trained plan, ReplanningPolicy."""
    env = DroneSwarmEnv(LANES, action_noise=0.02, wind=[0.01, -0.005])
    planner, warm = make_replanner("tsympocnet", lanes_plan.plan, steps=30,
                                   params=lanes_plan.params, latency_budget=None)
    policy = ReplanningPolicy(planner, plan=lanes_plan.plan, warm_start=warm, env=env,
                              every=100)
    flown = rollout(policy, env, seed=0)
    assert policy.stats["replans"] == 1, policy.stats  # at step 100 of 200
    assert np.linalg.norm(flown.positions[-1] - LANES.goals, axis=-1).max() < 5e-3
    assert min(clearances(flown.positions, LANES).values()) > 0
