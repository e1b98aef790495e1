"""The IPOPT baseline: clearances equal tsymp_env.geometry, plans are feasible and optimal,
costates follow the Hamiltonian convention u = B^T p."""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from needs import needs_extra

casadi = needs_extra("casadi", "ipopt")

from scripts import load_script  # noqa: E402

from planners.baselines.collocation import constraints as CC  # noqa: E402
from planners.baselines.collocation.config import CollocationConfig, CollocationWarmStart  # noqa: E402
from planners.baselines.collocation.planner import (  # noqa: E402
    CollocationPlanner,
    _initial_guess,
    solve_collocation,
)
from planners.baselines.collocation.warm_start import roundabout_guess  # noqa: E402
from planners.plan import load_plan, save_plan  # noqa: E402
from planners.problem import ControlProblem  # noqa: E402
from tsymp_env import geometry as G  # noqa: E402
from tsymp_env.builtins import make_scenario  # noqa: E402
from tsymp_env.dynamics import rk4_step  # noqa: E402
from tsymp_env.scenario import Scenario  # noqa: E402


def _evaluate(expr_of_w, points: np.ndarray) -> np.ndarray:
    """Evaluates a CasADi expression of one position on each point, via an SX Function."""
    w = casadi.SX.sym("w", points.shape[1])
    expr = expr_of_w(w)
    f = casadi.Function("f", [w], [casadi.vertcat(*expr) if isinstance(expr, list) else expr])
    return np.asarray(f.map(len(points))(points.T)).T


def _inverse_smooth(g: np.ndarray, big: float) -> np.ndarray:
    """Clearance d - R from the smooth form g = (d^2 - R^2) / (2 R)."""
    return np.sqrt(2 * big * g + big**2) - big


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1])
def test_clearances_agree_with_geometry(dim: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-1.0, 1.0, (200, dim))
    radius = 0.05
    # pairs: against a fixed other drone
    other = rng.uniform(-0.3, 0.3, dim)
    both = np.stack([np.broadcast_to(other, pts.shape), pts], axis=1)  # (P, 2, dim)
    ref = np.asarray(jax.vmap(lambda b: G.pair_clearances(b, radius))(jnp.asarray(both)))[:, 0]
    got = _evaluate(lambda w: CC.pair_clearance(other, w, radius), pts)[:, 0]
    np.testing.assert_allclose(got, ref, atol=2e-6)
    smooth = _evaluate(lambda w: CC.pair_constraint(other, w, radius), pts)[:, 0]
    np.testing.assert_array_equal(np.sign(smooth), np.sign(got))
    np.testing.assert_allclose(_inverse_smooth(smooth, 2 * radius), got, atol=1e-12)
    # circles
    center, r_o = rng.uniform(-0.3, 0.3, dim), 0.3
    ref = np.asarray(G.circle_clearances(jnp.asarray(pts), jnp.asarray(center[None]),
                                         jnp.asarray([r_o]), radius))[:, 0]
    got = _evaluate(lambda w: CC.circle_clearance(w, center, r_o, radius), pts)[:, 0]
    np.testing.assert_allclose(got, ref, atol=2e-6)
    smooth = _evaluate(lambda w: CC.circle_constraint(w, center, r_o, radius), pts)[:, 0]
    np.testing.assert_array_equal(np.sign(smooth), np.sign(got))
    np.testing.assert_allclose(_inverse_smooth(smooth, r_o + radius), got, atol=1e-12)
    # segments, including a degenerate one (a point)
    a, b, hw = rng.uniform(-0.5, 0.5, dim), rng.uniform(-0.5, 0.5, dim), 0.02
    for end in (b, a):
        ref = np.asarray(G.segment_clearances(jnp.asarray(pts), jnp.asarray(a[None]),
                                              jnp.asarray(end[None]), jnp.asarray([hw]),
                                              radius))[:, 0]
        got = _evaluate(lambda w, end=end: CC.segment_clearance(w, a, end, hw, radius), pts)
        np.testing.assert_allclose(got[:, 0], ref, atol=2e-6)
        smooth = _evaluate(lambda w, end=end: CC.segment_constraint(w, a, end, hw, radius), pts)
        np.testing.assert_array_equal(np.sign(smooth[:, 0]), np.sign(got[:, 0]))
        np.testing.assert_allclose(_inverse_smooth(smooth[:, 0], hw + radius), got[:, 0],
                                   atol=1e-12)
    # boxes: points inside, outside, near edges and corners
    low, high = -np.full(dim, 0.3) + rng.uniform(-0.1, 0.1, dim), np.full(dim, 0.4)
    ref = np.asarray(G.box_clearances(jnp.asarray(pts), jnp.asarray(low[None]),
                                      jnp.asarray(high[None]), radius))[:, 0]
    got = _evaluate(lambda w: CC.box_clearance(w, low, high, radius), pts)[:, 0]
    assert (ref < -radius).any() and (ref > 0).any()  # both inside and outside sampled
    np.testing.assert_allclose(got, ref, atol=2e-6)
    # walls
    room = np.stack([np.full(dim, -0.9), np.full(dim, 0.8)], axis=1)
    ref = np.asarray(G.wall_clearances(jnp.asarray(pts), jnp.asarray(room), radius))
    got = _evaluate(lambda w: CC.wall_clearances_ca(w, room, radius), pts)
    np.testing.assert_allclose(got, ref, atol=2e-6)


def test_resampling_integrator_is_the_environment_rk4() -> None:
    rng = np.random.default_rng(3)
    m, d, drag, h = 3, 2, 1.0, 0.07
    w, v, u = rng.normal(size=(m, d)), rng.normal(size=(m, d)), rng.normal(size=(m, d))
    x = np.concatenate([w.ravel(), v.ravel()])[:, None]
    got = CC._rk4(x, u.ravel()[:, None], np.array([h]), drag, m * d, 1, np.abs)[:, 0]
    w1, v1 = rk4_step(jnp.asarray(w), jnp.asarray(v), jnp.asarray(u), h, drag)
    np.testing.assert_allclose(got, np.concatenate([np.ravel(w1), np.ravel(v1)]), atol=1e-5)


@pytest.fixture(scope="module", params=[0.0, 1.0], ids=["k0", "k1"])
def single_plan(request):
    scenario = make_scenario("single_obstacle", drag=request.param)
    return scenario, solve_collocation(scenario)


# Independent brackets of the single-obstacle optimum (hard constraint):
# - below, k = 0: the unconstrained rest-to-rest optimum, 6 |D|^2 / T^3 = 0.012 (|D|^2 = 2);
# - above: the cost int 1/2|p_v|^2 of the log-barrier extremal at eps = l = 1e-3 0.8^4,
#   an indirect solution independent of this module: k = 0 by scipy's solve_bvp from a
#   hand-made detour (p(0) = OBSTACLE_P0 of test_shooting_exact.py), k = 1 by 20-segment
#   multiple shooting (residual 1e-7). Each keeps 5-6 mm off the circle, so it is feasible
#   and costs a little more than the hard-constrained optimum (0.016148, 0.018848).
_STRAIGHT_LINE = {0.0: 6 * 2 / 10.0**3}
_BARRIER_COST = {0.0: 0.016148, 1.0: 0.018848}


def test_single_obstacle_avoids_circle_and_converges(single_plan) -> None:
    scenario, plan = single_plan
    m = plan.meta.metrics
    assert m["status"] == "Solve_Succeeded" and m["converged"]
    assert m["min_obstacle_clearance"] >= 0 and m["min_wall_clearance"] >= 0
    assert m["min_obstacle_clearance"] < 1e-3  # the optimum touches the circle
    assert m["terminal_error"] < 1e-9 and m["terminal_velocity_error"] < 1e-6
    assert m["cost_true"] <= _BARRIER_COST[scenario.drag]  # no worse than a feasible path
    assert m["cost_true"] >= 0.97 * _BARRIER_COST[scenario.drag]  # the barrier costs ~2 %
    assert m["cost_true"] > _STRAIGHT_LINE.get(scenario.drag, 0.0)
    # the published-style cost reads about 3% below the true integral
    assert 0.95 < m["cost"] / m["cost_true"] < 1.0
    assert plan.meta.planner == "ipopt" and plan.positions.shape == (1001, 1, 2)


def test_plan_file_round_trip(single_plan, tmp_path) -> None:
    _, plan = single_plan
    save_plan(plan, tmp_path / "plan.npz")
    loaded = load_plan(tmp_path / "plan.npz")
    np.testing.assert_array_equal(loaded.positions, plan.positions)
    assert loaded.meta.metrics["status"] == "Solve_Succeeded"


def test_controls_equal_velocity_block_of_costate(single_plan) -> None:
    """u = B^T p (velocity block of p) with p from the dynamics multipliers: exact at the
    interval midpoints for k = 0 (the discrete adjoint), O(dt^2) with drag."""
    scenario, plan = single_plan
    mid = np.arange(5, 1000, 10)  # t_k + dt / 2 on the 1001-point grid, N = 100
    u, p_v = plan.controls[mid], plan.costates[mid][..., scenario.dim:]
    tol = 1e-5 if scenario.drag == 0 else 1e-3
    assert np.abs(u - p_v).max() <= tol * np.abs(u).max()


def test_costates_follow_the_hamiltonian_equations() -> None:
    """Free flight with drag and a velocity cost: p' = -dH/dx of planners.problem (eps = 0),
    checked on the node differences of p against the midpoint state."""
    scenario = Scenario(name="free", dim=2, horizon=4.0, drag=1.0, radius=0.05,
                        starts=[[0.0, 0.0], [1.0, 1.0]], goals=[[1.0, 0.5], [0.0, 1.5]],
                        velocity_cost=1.0)
    plan = solve_collocation(scenario, n_intervals=100, n_output=1001)
    assert plan.meta.metrics["converged"]
    problem = ControlProblem.from_scenario(scenario)
    nodes, mid = np.arange(0, 1001, 10), np.arange(5, 1000, 10)

    def flat(a: np.ndarray) -> np.ndarray:  # (K, M, 2 d) per drone -> global layout
        d = scenario.dim
        return np.concatenate([a[..., :d].reshape(len(a), -1), a[..., d:].reshape(len(a), -1)],
                              axis=1)

    p = flat(plan.costates)
    x = np.concatenate([plan.positions.reshape(1001, -1), plan.velocities.reshape(1001, -1)], 1)
    field = jax.jit(jax.vmap(lambda x, p: problem.hamiltonian_vector_field(x, p, 0.0, 1.0)))
    xdot, rhs = (np.asarray(a) for a in field(jnp.asarray(x[mid]), jnp.asarray(p[mid])))
    dp = np.diff(p[nodes], axis=0) / (scenario.horizon / 100)
    assert np.abs(dp - rhs).max() <= 1e-2 * np.abs(rhs).max()
    dx = np.diff(x[nodes], axis=0) / (scenario.horizon / 100)
    assert np.abs(dx - xdot).max() <= 1e-2 * np.abs(xdot).max()


def roundabout_cost(scenario: Scenario, amplitude: float) -> float:
    """int 1/2 sum |w''|^2 of the roundabout paths (k = 0), checked collision-free here."""
    from planners.guesses.paths import roundabout_paths

    tau = np.linspace(0.0, 1.0, 4001)
    t = tau * scenario.horizon
    w, v = roundabout_paths(scenario.starts, scenario.goals, scenario.start_velocities,
                            scenario.goal_velocities, scenario.horizon, tau, amplitude)
    gaps = np.linalg.norm(w[:, :, None] - w[:, None, :], axis=-1) + 9 * np.eye(len(w[0]))
    assert gaps.min() > 2 * scenario.radius  # a feasible path: its cost bounds the optimum
    assert (scenario.room[:, 1] - scenario.radius - np.abs(w)).min() > 0
    u = np.gradient(v, t, axis=0, edge_order=2)
    return float(np.trapezoid(0.5 * np.sum(u**2, axis=(1, 2)), t))


def test_room_swap_8_matches_reference_and_is_feasible_on_the_grid() -> None:
    scenario = make_scenario("room_swap", n_agents=8)
    plan = solve_collocation(scenario)
    m = plan.meta.metrics
    assert m["converged"]
    # Bracketed independently: above the straight lines' closed-form 0.072 (which collide
    # at the centre), below a collision-free roundabout's cost (0.072 + 1.17 a^2).
    assert 0.072 < m["cost_true"] <= roundabout_cost(scenario, 0.045)
    assert m["min_pair_clearance"] >= 0 and m["min_wall_clearance"] >= 0
    assert m["collision_steps"] == 0
    # lazily: far fewer pair constraints than all pairs at all nodes and midpoints
    assert 0 < m["lazy_constraints"] < 28 * 199


def test_warm_start_replans_cheaply() -> None:
    scenario = make_scenario("single_obstacle")
    planner = CollocationPlanner(n_intervals=50)
    plan, warm = planner.plan(scenario)
    assert isinstance(warm, CollocationWarmStart) and warm.states.shape == (51, 4)
    again, _ = planner.plan(scenario, warm_start=warm)
    from_plan, _ = planner.plan(scenario, warm_start=plan)
    for p in (again, from_plan):
        assert p.meta.metrics["converged"]
        assert p.meta.metrics["cost_true"] == pytest.approx(
            plan.meta.metrics["cost_true"], rel=1e-6)
        assert p.meta.metrics["iterations"] < plan.meta.metrics["iterations"]
    # re-planning from a displaced start: the warm start is moved onto the new start
    moved = scenario.replace(starts=[[-0.45, 0.5]], start_velocities=[[0.02, -0.01]])
    replan, _ = planner.plan(moved, warm_start=warm)
    assert replan.meta.metrics["converged"]
    np.testing.assert_allclose(replan.positions[0], [[-0.45, 0.5]], atol=1e-8)
    np.testing.assert_allclose(replan.velocities[0], [[0.02, -0.01]], atol=1e-8)


def test_margin_inflates_the_radius() -> None:
    plan = solve_collocation(make_scenario("single_obstacle"), n_intervals=40, margin=0.01)
    assert plan.meta.margin == 0.01
    assert plan.meta.metrics["min_obstacle_clearance"] >= 0.01 - 1e-6


def test_roundabout_guess_goes_right_and_keeps_the_ends() -> None:
    scenario = make_scenario("room_swap", n_agents=8)
    guess = roundabout_guess(scenario, 20, amplitude=0.25)
    x = guess.states
    n = scenario.n_agents * 2
    np.testing.assert_allclose(x[0, :n], scenario.starts.ravel(), atol=1e-12)
    np.testing.assert_allclose(x[-1, :n], scenario.goals.ravel(), atol=1e-12)
    np.testing.assert_allclose(x[[0, -1], n:], 0.0, atol=1e-12)
    mid = x[10, :n].reshape(-1, 2) - 0.5 * (scenario.starts + scenario.goals)
    delta = scenario.goals - scenario.starts
    cross = delta[:, 0] * mid[:, 1] - delta[:, 1] * mid[:, 0]  # < 0: right of travel
    assert np.all(cross < 0)
    np.testing.assert_allclose(np.linalg.norm(mid, axis=1),
                               0.25 * np.linalg.norm(delta, axis=1))


def test_slots_guess_keeps_a_3d_column_clear_of_the_box_at_the_nodes() -> None:
    swarm = make_scenario("swarm3d")
    column = np.where(swarm.starts[:, 0] == 0.0)[0]
    scenario = Scenario(name="column", dim=3, horizon=10.0, radius=0.2,
                        starts=swarm.starts[column], goals=swarm.goals[column],
                        obstacles=swarm.obstacles)
    guess = _initial_guess(scenario, CollocationConfig(n_intervals=50, guess="slots"))
    m = len(column)
    pos = guess.states[:, : 3 * m].reshape(51, m, 3)
    g = scenario.geometry()
    for w in pos:
        c = G.clearances_numpy(w, g, scenario.radius)
        assert c["obstacles"].min() > 0 and c["pairs"].min() > 0
    np.testing.assert_allclose(pos[[0, -1]], np.stack([scenario.starts, scenario.goals]),
                               atol=1e-12)


@pytest.mark.slow
@pytest.mark.slow_ci
def test_grid_guess_threads_the_maze() -> None:
    """The auto guess keeps the roundabout where it is free and routes the others on the
    grid: every node of the guess is clear of every wall segment (drone radius included)."""
    scenario = make_scenario("maze")
    guess = _initial_guess(scenario, CollocationConfig(n_intervals=50))
    m, d = scenario.n_agents, scenario.dim
    pos = guess.states[:, : m * d].reshape(51, m, d)
    clear = np.asarray(jax.vmap(lambda w: G.obstacle_clearances(w, scenario.geometry(),
                                                                scenario.radius))(
        jnp.asarray(pos)))
    assert clear.min() >= 0
    np.testing.assert_allclose(pos[0], scenario.starts, atol=1e-12)
    np.testing.assert_allclose(pos[-1], scenario.goals, atol=1e-12)


@pytest.mark.parametrize(("key", "value", "match"), [
    ("n_intervals", 0, "`n_intervals` must be an int >= 1"),
    ("n_intervals", 2.5, "`n_intervals` must be an int >= 1"),
    ("n_output", 2, "`n_output` must be an int >= 3"),
    ("seed", -1, "`seed` must be an int >= 0"),
    ("margin", -0.1, "`margin` must be a finite number >= 0"),
    ("activation", 0.0, "`activation` must be a finite number > 0"),
    ("time_limit", 0.0, "`time_limit` must be > 0 seconds or None"),
    ("guess", "straight", "`guess` must be one of"),
])
def test_bad_config_raises(key: str, value, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CollocationConfig(**{key: value})


def test_bad_arguments_raise() -> None:
    scenario = make_scenario("single_obstacle")
    with pytest.raises(TypeError, match="`scenario` must be a Scenario"):
        solve_collocation("single_obstacle")
    with pytest.raises(TypeError, match="`warm_start` must be a CollocationWarmStart"):
        solve_collocation(scenario, warm_start=np.zeros(3))
    warm = roundabout_guess(make_scenario("room_swap", n_agents=8), 10)
    with pytest.raises(ValueError, match="`warm_start` has states of size"):
        solve_collocation(scenario, warm_start=warm)
    with pytest.raises(ValueError, match="either `config` or options"):
        CollocationPlanner(CollocationConfig(), n_intervals=3)
    with pytest.raises(TypeError, match="`config` must be a CollocationConfig"):
        CollocationPlanner({"n_intervals": 3})


def test_time_limit_is_reported() -> None:
    plan = solve_collocation(make_scenario("room_swap", n_agents=8), time_limit=1e-3)
    m = plan.meta.metrics
    assert m["status"] == "Maximum_WallTime_Exceeded" and not m["converged"]


def test_missing_casadi_names_the_extra(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(ImportError, match="`ipopt` extra"):
        solve_collocation(make_scenario("single_obstacle"))


def _scale_module():
    return load_script("benchmarks/scale.py")


def test_scale_benchmark_bounds_match_the_published_ones() -> None:
    scale = _scale_module()
    bounds = [scale.straight_line_bound(scale.make(f"room_swap_{m}")) for m in (8, 16, 32, 64)]
    np.testing.assert_allclose(bounds, [0.072, 0.132, 0.1997, 0.4267], atol=1e-4)
    assert scale.straight_line_bound(scale.make("swarm3d")) == pytest.approx(31.56, abs=0.01)


@pytest.mark.slow
@pytest.mark.slow_ci
def test_scale_benchmark_quick_run(tmp_path) -> None:
    """`benchmarks/scale.py` end to end on room_swap_8 (IPOPT, in a subprocess)."""
    scale = _scale_module()
    out = tmp_path / "scale.json"
    assert scale.main(["--quick", "--out", str(out)]) == 0
    rows = scale._load(str(out))
    assert len(rows) == 1 and rows[0]["status"] == "Solve_Succeeded"
    assert 0.072 < rows[0]["cost_true"] <= roundabout_cost(scale.make("room_swap_8"), 0.045)
    assert "| room_swap_8 | ipopt | 0 |" in scale.format_table(rows)
    # The verdict of the plan flown in the environment (IPOPT's: clear by 1e-5, flies clean).
    assert rows[0]["feasible"] is True and rows[0]["flight_success"] is True
    assert scale.format_table(rows).endswith("| feasible |")
    touched = {**rows[0], "feasible": False, "flight_success": False,
               "flight_min_clearance": -1.2e-3}
    assert scale.format_table([touched]).endswith("| infeasible (flight D = -1.2e-03) |")
