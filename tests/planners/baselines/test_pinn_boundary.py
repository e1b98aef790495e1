"""The PINN baseline on the shared trainer: trains, honours the boundary by penalty, plans."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from planners.baselines.pinn import pinn_model
from planners.pipeline import plan_scenario
from planners.problem import ControlProblem
from planners.tsympocnet.config import TSympOCNetConfig
from planners.tsympocnet.trainer import Trainer
from tsymp_env.builtins import make_scenario

pytestmark = pytest.mark.usefixtures("jax_compile_cache")

CFG = TSympOCNetConfig(pinn_width=16, pinn_depth=2, stages=1, adam_steps=300, lbfgs_steps=0,
                       n_times=32, latent_grid=101, chunk=100, learning_rate=1e-2,
                       activation="tanh", stop_rtol=0.9)  # the PINN runs every step anyway


@pytest.fixture(scope="module")
def pinn_plan():
    """One short PINN plan of single_obstacle (300 Adam steps), shared by the tests below."""
    return plan_scenario("single_obstacle", method="pinn", config=CFG, n_times=51)


def test_pinn_learns_boundary_and_lowers_loss(pinn_plan):
    s = make_scenario("single_obstacle")
    prob = ControlProblem.from_scenario(s)
    model = pinn_model(prob, CFG)
    tr = Trainer(model, prob, CFG)
    data = tr.stage_data(prob, CFG.eps0, CFG.l0)
    init = model.init(jax.random.PRNGKey(0))
    loss0 = float(tr.evaluate(init, data)[0])
    loss1 = float(tr.evaluate(pinn_plan.params, data)[0])
    assert loss1 < loss0 / 10
    x, *_ = jax.jit(lambda p: model.trajectory(p, data.latent, jnp.asarray([0.0, 10.0])))(
        pinn_plan.params)
    # boundary held by the penalty only: close (seeds 0-2 read 2e-4 to 1.4e-3), not exact
    err = np.abs(np.asarray(x) - np.stack([prob.x0, prob.xT]))
    assert err.max() < 5e-3  # a tenth of the drone radius


def test_plan_with_pinn_method(pinn_plan):
    res = pinn_plan
    assert res.plan.meta.planner == "pinn"
    assert res.plan.positions.shape == (51, 1, 2)
    # The baseline trains its whole budget: no early stop, whatever the config asks.
    assert res.plan.meta.config["stop_rtol"] is None
    assert res.plan.meta.metrics["iterations"] == CFG.adam_steps
    assert not any(h["stopped_early"] for h in res.history)
    goal = make_scenario("single_obstacle").goals
    assert res.plan.meta.metrics["terminal_error"] == pytest.approx(
        float(np.linalg.norm(res.plan.positions[-1] - goal, axis=-1).max()), rel=1e-6)


def test_plan_metrics_report_start_and_kinematic_error():
    """start_error mirrors terminal_error at t = 0; kinematic_error = max |dw/dt - v|."""
    from planners.pipeline import plan_metrics
    s = make_scenario("single_obstacle")
    t = np.linspace(0.0, s.horizon, 201)
    tau = (t / s.horizon)[:, None, None]
    w = s.starts + (s.goals - s.starts) * (3 * tau**2 - 2 * tau**3)  # rest-to-rest cubic
    v = (s.goals - s.starts) * (6 * tau - 6 * tau**2) / s.horizon
    kw = dict(hamiltonian_residual=0.0, runtime_s=0.0, iterations=0, seed=0)
    m = plan_metrics(s, t, w, v, np.zeros_like(v), **kw)
    assert m["start_error"] < 1e-12 and m["start_velocity_error"] < 1e-12
    assert m["kinematic_error"] < 1e-4
    # positions moving at constant speed while the velocity block stays at rest (the
    # under-trained PINN's failure): kinematic_error shows the full speed
    w_lin = s.starts + (s.goals - s.starts) * tau
    m = plan_metrics(s, t, w_lin + 0.01, v, np.zeros_like(v), **kw)
    speed = np.linalg.norm(s.goals - s.starts, axis=-1).max() / s.horizon
    assert m["kinematic_error"] > 0.9 * speed
    assert abs(m["start_error"] - 0.01 * np.sqrt(2)) < 1e-9


def test_pinn_plan_reports_its_boundary_and_kinematic_errors(pinn_plan):
    res = pinn_plan
    m = res.plan.meta.metrics
    x0 = res.plan.positions[0]
    assert m["start_error"] == pytest.approx(
        float(np.linalg.norm(x0 - make_scenario("single_obstacle").starts, axis=-1).max()))
    speed = np.gradient(res.plan.positions, res.plan.times, axis=0, edge_order=2)
    assert m["kinematic_error"] == pytest.approx(
        float(np.linalg.norm(speed - res.plan.velocities, axis=-1).max()), rel=1e-6)


@pytest.mark.slow
@pytest.mark.slow_ci
def test_pinn_room_swap_8_fast_preset_connects_and_respects_lower_bound():
    """The fast-preset PINN plan starts and ends at the boundary states, moves its positions
    with its velocities, and costs at least the straight-line bound 0.072 (less the ~2 % the
    published 200-point cost reads low). With the input t / T it read 0.0035, D < 0 and
    max |dw/dt - v| = 0.14 (positions at constant speed, velocities at rest at the ends)."""
    res = plan_scenario(make_scenario("room_swap", n_agents=8), method="pinn", preset="fast",
                        seed=0, n_times=201)
    m = res.plan.meta.metrics
    assert m["start_error"] < 5e-3 and m["terminal_error"] < 5e-3
    assert m["start_velocity_error"] < 5e-3 and m["terminal_velocity_error"] < 5e-3
    # Measured 0.032 - 0.084 over seeds 0, 1 and jax 0.10.1 / 0.10.2 (docs/planner.md: the
    # PINN's fast-preset plan moves with the XLA version); the failure 0.14; bound halfway.
    assert m["kinematic_error"] < 0.11
    assert m["cost"] >= 0.072 * 0.97
