"""Shooting validator: exact solutions, convergence, boundary conditions, bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_bvp

from planners.plan import Plan, PlanMeta
from planners.problem import ControlProblem
from planners.validation.shooting import (
    flat_to_plan_costates,
    plan_costates_flat,
    plan_penalty_parameters,
    solve_shooting,
    validate_by_shooting,
)
from tsymp_env.builtins import make_scenario
from tsymp_env.scenario import Scenario

T = 10.0
EPS = L = 1e-3 * 0.8**4  # the final stage of the published single-agent schedule
# p(0) of single_obstacle (k = 0, eps = l = 1e-3 0.8^4): scipy's solve_bvp (collocation,
# independent of the shooting code) from a hand-made detour around the circle gives
# [0.0260437, -0.0184309, 0.0950961, -0.0364667]; test_solve_bvp_finds_obstacle_p0 re-derives
# it, and multiple shooting from the same detour finds it too (test_multiple_shooting_...).
OBSTACLE_P0 = np.array([0.02604372, -0.01843094, 0.09509613, -0.03646676])


def rough_detour(times: np.ndarray) -> np.ndarray:
    """(w, v, p_w, p_v) of a sideways bump of 0.3 at mid-course, by finite differences."""
    tau = times / T
    bump = 0.3 * 16 * tau**2 * (1 - tau) ** 2
    w = (np.array([-0.5, 0.5]) + np.array([1.0, -1.0]) * (3 * tau**2 - 2 * tau**3)[:, None]
         + np.array([1.0, 1.0]) / np.sqrt(2) * bump[:, None])
    v = np.gradient(w, times, axis=0, edge_order=2)
    pv = np.gradient(v, times, axis=0, edge_order=2)
    pw = -np.gradient(pv, times, axis=0, edge_order=2)
    return np.concatenate([w, v, pw, pv], axis=-1)


def free_scenario(drag: float = 0.0) -> Scenario:
    """One drone, corner to corner, no room and no obstacle: the penalty is identically 0."""
    return Scenario(name="free", dim=2, horizon=T, drag=drag, radius=0.05, room=None,
                    starts=[[-0.5, 0.5]], goals=[[0.5, -0.5]])


def cubic(scenario: Scenario, times: np.ndarray) -> tuple[np.ndarray, ...]:
    """Rest-to-rest cubic w0 + (wT - w0)(3 tau^2 - 2 tau^3): positions, velocities, p."""
    delta = scenario.goals - scenario.starts
    tau = (times / T)[:, None, None]
    w = scenario.starts + delta * (3 * tau**2 - 2 * tau**3)
    v = delta * (6 * tau - 6 * tau**2) / T
    u = delta * (6 - 12 * tau) / T**2  # p_v = u
    pw = np.broadcast_to(12 * delta / T**3, u.shape)  # p_v' = -p_w, p_w constant
    return w, v, u, np.concatenate([pw, u], axis=-1)


def make_plan(scenario: Scenario, times: np.ndarray, w: np.ndarray, v: np.ndarray,
              costates: np.ndarray, **meta: object) -> Plan:
    d = scenario.dim
    return Plan(times, w, v, costates[..., d:], costates,
                PlanMeta(scenario=scenario.to_dict(), planner="test", **meta))


@pytest.fixture(scope="module")
def free_problem() -> ControlProblem:
    return ControlProblem.from_scenario(free_scenario())


@pytest.fixture(scope="module")
def drag_problem() -> ControlProblem:
    return ControlProblem.from_scenario(free_scenario(drag=1.0))


def test_layout_round_trip() -> None:
    rng = np.random.default_rng(0)
    costates = rng.normal(size=(5, 3, 4))
    flat = plan_costates_flat(costates)
    assert flat.shape == (5, 12)
    np.testing.assert_array_equal(flat[:, :6], costates[:, :, :2].reshape(5, 6))
    np.testing.assert_array_equal(flat_to_plan_costates(flat, 3, 2), costates)


def test_free_cubic_is_reproduced_from_its_exact_costate() -> None:
    scenario = free_scenario()
    times = np.linspace(0, T, 201)
    w, v, _, p = cubic(scenario, times)
    plan = make_plan(scenario, times, w, v, p, eps=EPS, l=L)
    report = validate_by_shooting(plan)
    assert report.converged and report.iterations == 0
    assert report.residual_norm < 1e-10
    assert report.max_position_gap < 1e-10
    assert report.max_costate_gap < 1e-10
    assert (report.eps, report.l) == (EPS, L)
    np.testing.assert_allclose(report.velocities, v, atol=1e-10)


def test_free_cubic_costate_is_found_from_a_bad_guess(free_problem: ControlProblem) -> None:
    _, _, _, p = cubic(free_scenario(), np.array([0.0]))
    exact = plan_costates_flat(p)[0]
    sol = solve_shooting(free_problem, 1.5 * exact + 0.01, eps=EPS, l=L)
    assert sol.converged and sol.initial_residual_norm > 1.0
    np.testing.assert_allclose(sol.p0, exact, atol=1e-12)


@pytest.mark.parametrize("segments", [1, 4])
def test_drag_converges_from_perturbed_costate_and_meets_the_boundary(
        drag_problem: ControlProblem, segments: int) -> None:
    times = np.linspace(0, T, 101)
    w, v, _, p = cubic(free_scenario(drag=1.0), times)
    guess_states = np.concatenate([w.reshape(101, -1), v.reshape(101, -1),
                                   plan_costates_flat(p)], axis=-1)
    sol = solve_shooting(drag_problem, guess_states[0, 4:], eps=EPS, l=L, times=times,
                         segments=segments, guess_times=times, guess_states=guess_states)
    n = drag_problem.state_dim
    assert sol.converged and sol.initial_residual_norm > 0.1 and sol.iterations >= 2
    np.testing.assert_allclose(sol.states[0, :n], drag_problem.x0, atol=1e-12)
    np.testing.assert_allclose(sol.states[-1, :n], drag_problem.xT, atol=1e-6)
    # Independent check: scipy's collocation BVP solver on the same Hamiltonian system.
    field = jax.jit(jax.vmap(lambda z: jnp.concatenate(
        drag_problem.hamiltonian_vector_field(z[:n], z[n:], EPS, L)), in_axes=1, out_axes=1))

    def rhs(_t: np.ndarray, z: np.ndarray) -> np.ndarray:
        with jax.enable_x64(True):
            return np.asarray(field(jnp.asarray(z)))

    def bc(za: np.ndarray, zb: np.ndarray) -> np.ndarray:
        return np.concatenate([za[:n] - drag_problem.x0, zb[:n] - drag_problem.xT])

    ref = solve_bvp(rhs, bc, times, guess_states.T, tol=1e-8)
    assert ref.status == 0
    np.testing.assert_allclose(sol.p0, ref.sol(0.0)[n:], atol=1e-5)
    np.testing.assert_allclose(sol.states[:, :2], ref.sol(times)[:2].T, atol=1e-5)


def test_scipy_integrator_agrees_with_jax(drag_problem: ControlProblem) -> None:
    _, _, _, p = cubic(free_scenario(drag=1.0), np.array([0.0]))
    guess = plan_costates_flat(p)[0]
    times = np.linspace(0, T, 51)
    jax_sol = solve_shooting(drag_problem, guess, eps=EPS, l=L, times=times)
    sp_sol = solve_shooting(drag_problem, guess, eps=EPS, l=L, times=times, method="DOP853")
    assert jax_sol.converged and sp_sol.converged
    np.testing.assert_allclose(sp_sol.p0, jax_sol.p0, atol=1e-7)
    np.testing.assert_allclose(sp_sol.states, jax_sol.states, atol=1e-6)


@pytest.fixture(scope="module")
def obstacle_problem() -> ControlProblem:
    return ControlProblem.from_scenario(make_scenario("single_obstacle"))


def test_single_obstacle_converges_from_a_close_costate(obstacle_problem: ControlProblem) -> None:
    guess = OBSTACLE_P0 * (1 + 1e-3 * np.array([1.0, -1.0, 1.0, 1.0]))
    sol = solve_shooting(obstacle_problem, guess, eps=EPS, l=L, max_iterations=40)
    n = obstacle_problem.state_dim
    assert sol.converged, sol.message
    assert sol.initial_residual_norm > 1e-3 > 1e-6 > sol.residual_norm
    np.testing.assert_allclose(sol.p0, OBSTACLE_P0, atol=1e-6)
    np.testing.assert_allclose(sol.states[-1, :n], obstacle_problem.xT, atol=1e-6)
    clearance = np.linalg.norm(sol.states[:, :2], axis=-1) - 0.2
    assert 0 < clearance.min() < 0.02  # goes round the circle, close to it


@pytest.mark.slow
@pytest.mark.slow_ci
def test_multiple_shooting_finds_the_obstacle_solution_from_a_rough_detour(
        obstacle_problem: ControlProblem) -> None:
    times = np.linspace(0, T, 2001)
    guess = rough_detour(times)
    single = solve_shooting(obstacle_problem, guess[0, 4:], eps=EPS, l=L, max_iterations=10)
    assert not single.converged  # single shooting cannot start this far out
    sol = solve_shooting(obstacle_problem, guess[0, 4:], eps=EPS, l=L, segments=20,
                         guess_times=times, guess_states=guess, max_iterations=40)
    assert sol.converged, sol.message
    np.testing.assert_allclose(sol.p0, OBSTACLE_P0, atol=1e-6)


@pytest.mark.slow  # several minutes: the barrier's boundary layer needs thousands of nodes
@pytest.mark.slow_ci
def test_solve_bvp_finds_obstacle_p0(obstacle_problem: ControlProblem) -> None:
    """OBSTACLE_P0 from scipy's solve_bvp on the Hamiltonian system, from the rough detour."""
    n = obstacle_problem.state_dim
    field = jax.jit(jax.vmap(lambda z: jnp.concatenate(
        obstacle_problem.hamiltonian_vector_field(z[:n], z[n:], EPS, L)), in_axes=1,
        out_axes=1))

    def rhs(_t: np.ndarray, z: np.ndarray) -> np.ndarray:
        with jax.enable_x64(True):
            return np.asarray(field(jnp.asarray(z)))

    def bc(za: np.ndarray, zb: np.ndarray) -> np.ndarray:
        return np.concatenate([za[:n] - obstacle_problem.x0, zb[:n] - obstacle_problem.xT])

    times = np.linspace(0, T, 201)
    ref = solve_bvp(rhs, bc, times, rough_detour(times).T, tol=1e-6, max_nodes=20000)
    np.testing.assert_allclose(ref.sol(0.0)[n:], OBSTACLE_P0, atol=2e-6)
    np.testing.assert_allclose(ref.sol(T)[:n], obstacle_problem.xT, atol=1e-6)


def test_bad_input_raises_clear_errors(free_problem: ControlProblem) -> None:
    scenario = free_scenario()
    times = np.linspace(0, T, 11)
    w, v, _, p = cubic(scenario, times)
    with pytest.raises(ValueError, match=r"`eps` was not given and the plan lacks it"):
        validate_by_shooting(make_plan(scenario, times, w, v, p))
    with pytest.raises(ValueError, match=r"`meta.l` must be a finite number > 0"):
        validate_by_shooting(make_plan(scenario, times, w, v, p, eps=EPS, l=-1.0))
    with pytest.raises(TypeError, match=r"`eps` must be a number, got 'big'"):
        plan_penalty_parameters(make_plan(scenario, times, w, v, p), eps="big", l=1.0)
    bad = make_plan(scenario, times, w, v, p, eps=EPS, l=L)._replace(costates=p[:, :, :2])
    with pytest.raises(ValueError, match=r"`costates` must have shape"):
        validate_by_shooting(bad)
    with pytest.raises(ValueError, match=r"`margin` must be >= 0"):
        validate_by_shooting(make_plan(scenario, times, w, v, p, eps=EPS, l=L), margin=-0.1)
    with pytest.raises(ValueError, match=r"`p0` must have shape \(4,\)"):
        solve_shooting(free_problem, np.zeros(3), eps=EPS, l=L)
    with pytest.raises(ValueError, match=r"`p0` must be finite"):
        solve_shooting(free_problem, np.array([0.0, np.nan, 0.0, 0.0]), eps=EPS, l=L)
    with pytest.raises(ValueError, match=r"`method` must be one of"):
        solve_shooting(free_problem, np.zeros(4), eps=EPS, l=L, method="euler")
    with pytest.raises(ValueError, match=r"`rtol` must be a number > 0, got 0"):
        solve_shooting(free_problem, np.zeros(4), eps=EPS, l=L, rtol=0)
    with pytest.raises(ValueError, match=r"`segments` must be an int >= 1, got 0"):
        solve_shooting(free_problem, np.zeros(4), eps=EPS, l=L, segments=0)
    with pytest.raises(ValueError, match=r"`segments` > 1 needs `guess_times`"):
        solve_shooting(free_problem, np.zeros(4), eps=EPS, l=L, segments=3)
    with pytest.raises(ValueError, match=r"`guess_states` must be finite with shape \(11, 8\)"):
        solve_shooting(free_problem, np.zeros(4), eps=EPS, l=L, segments=3, guess_times=times,
                       guess_states=np.zeros((11, 4)))
    with pytest.raises(ValueError, match=r"`eps` must be a finite number > 0"):
        solve_shooting(free_problem, np.zeros(4), eps=0.0, l=L)
    with pytest.raises(ValueError, match=r"`times` must increase strictly inside \[0, 10.0\]"):
        solve_shooting(free_problem, np.zeros(4), eps=EPS, l=L, times=np.array([0.0, 11.0]))
