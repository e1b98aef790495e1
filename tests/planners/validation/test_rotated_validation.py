"""The rotated single-drone validation of four-drone plans (planners.validation.rotated)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planners.guesses.closed_form import cubic_plan
from planners.plan import Plan
from planners.validation.rotated import (
    quarter_turn,
    quarter_turn_of,
    rotate_single_agent,
    single_agent_scenario,
    validate_by_rotation,
)
from tsymp_env.builtins import make_scenario
from tsymp_env.metrics import trajectory_metrics

CORNERS = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])


def free_corners(velocity_cost: float = 0.0):
    """four_agents without walls and obstacles: the cubic is the exact (LQ) solution."""
    return dataclasses.replace(make_scenario("four_agents"), room=None, obstacles=(),
                               velocity_cost=velocity_cost, name="free_corners")


def with_penalty(plan: Plan) -> Plan:
    return plan._replace(meta=plan.meta.replace(eps=4e-4, l=4e-4))


@pytest.mark.parametrize("sense", [-1, 1])
def test_quarter_turn_is_a_rotation_of_order_four(sense: int) -> None:
    r = quarter_turn(sense)
    np.testing.assert_allclose(r @ r.T, np.eye(2))
    np.testing.assert_allclose(np.linalg.matrix_power(r, 4), np.eye(2))
    assert np.linalg.det(r) == pytest.approx(1.0)
    turned = r @ [1.0, 0.0]  # (1, 0) goes to (0, sense)
    np.testing.assert_allclose(turned, [0.0, sense], atol=1e-15)


def test_four_agents_is_clockwise_quarter_turn_symmetric() -> None:
    r = quarter_turn_of(make_scenario("four_agents"))
    np.testing.assert_allclose(r, quarter_turn(-1))
    np.testing.assert_allclose(CORNERS @ r.T, np.roll(CORNERS, -1, axis=0))


@pytest.mark.parametrize("drag", [0.0, 2.0])
def test_rotated_single_solution_meets_the_four_drone_boundary_and_costs_four_times(
        drag: float) -> None:
    four = make_scenario("four_agents", drag=drag)
    single = single_agent_scenario(four)
    assert single.n_agents == 1 and single.obstacles == four.obstacles
    plan1 = cubic_plan(single, 401)
    # a detour, so that the rotation is tested off the diagonal too
    bend = 0.2 * np.sin(np.pi * plan1.times / single.horizon)[:, None, None] * np.array([1.0, 1.0])
    w1 = plan1.positions + bend
    v1 = np.gradient(w1, plan1.times, axis=0, edge_order=2)
    r = quarter_turn_of(four)
    w, v, u, p = rotate_single_agent(r, w1, v1, plan1.controls, plan1.costates)
    assert w.shape == (401, 4, 2) and p.shape == (401, 4, 4)
    np.testing.assert_allclose(w[0], four.starts, atol=1e-12)
    np.testing.assert_allclose(w[-1], four.goals, atol=1e-12)
    m4 = trajectory_metrics(four, plan1.times, w, v, u)
    m1 = trajectory_metrics(single, plan1.times, w1, v1, plan1.controls)
    for key in ("cost", "cost_true", "cost_control"):
        assert m4[key] == pytest.approx(4 * m1[key], rel=1e-12)
    for key in ("min_obstacle_clearance", "min_wall_clearance"):
        assert m4[key] == pytest.approx(m1[key], abs=1e-6)
    # drone i+1 is R drone i, for positions and both costate blocks
    np.testing.assert_allclose(np.roll(w, -1, axis=1), w @ r.T, atol=1e-12)
    np.testing.assert_allclose(np.roll(p[..., 2:], -1, axis=1), p[..., 2:] @ r.T, atol=1e-12)


def test_exact_symmetric_plan_has_zero_gap() -> None:
    plan = with_penalty(cubic_plan(free_corners(), 201))
    rep = validate_by_rotation(plan)
    assert rep.converged and rep.segments == 1
    assert rep.max_position_gap < 1e-8 and rep.plan_asymmetry < 1e-12
    cost = trajectory_metrics(plan.scenario, plan.times, plan.positions)["cost"]
    assert 4 * rep.single_cost == pytest.approx(cost, rel=1e-9)
    np.testing.assert_allclose(rep.positions, plan.positions, atol=1e-8)


def test_the_gap_is_the_distance_to_the_plan() -> None:
    plan = with_penalty(cubic_plan(free_corners(), 201))
    bump = 0.01 * np.sin(np.pi * plan.times / 10.0)
    positions = plan.positions.copy()
    positions[:, 2, 0] += bump
    rep = validate_by_rotation(plan._replace(positions=positions), segments=(1,))
    assert rep.converged
    assert rep.max_position_gap == pytest.approx(0.01, abs=1e-6)
    np.testing.assert_allclose(rep.agent_gaps, [0, 0, 0.01, 0], atol=1e-6)
    assert rep.plan_asymmetry == pytest.approx(0.0075, abs=1e-6)  # 3/4 of the bump


def test_not_symmetric_scenarios_are_rejected() -> None:
    with pytest.raises(ValueError, match="2-D with 4 drones"):
        quarter_turn_of(make_scenario("room_swap", n_agents=8))
    swapped = dataclasses.replace(make_scenario("four_agents"),
                                  starts=CORNERS[[0, 2, 1, 3]], goals=-CORNERS[[0, 2, 1, 3]])
    with pytest.raises(ValueError, match="not quarter-turn symmetric"):
        quarter_turn_of(swapped)
    off_centre = dataclasses.replace(
        make_scenario("four_agents"),
        obstacles=(dataclasses.replace(make_scenario("four_agents").obstacles[0],
                                       center=np.array([0.05, 0.0])),))
    with pytest.raises(ValueError, match="obstacles are not invariant"):
        quarter_turn_of(off_centre)
    with pytest.raises(TypeError, match="must be a Scenario"):
        quarter_turn_of("four_agents")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="`sense`"):
        quarter_turn(2)


def test_bad_arguments_are_rejected() -> None:
    plan = with_penalty(cubic_plan(free_corners(), 51))
    with pytest.raises(ValueError, match="`eps_scale` must be a finite number > 0, got 0"):
        validate_by_rotation(plan, eps_scale=0)
    with pytest.raises(ValueError, match="`segments`"):
        validate_by_rotation(plan, segments=())
    with pytest.raises(ValueError, match="`agent` must be an int in \\[0, 4\\), got 4"):
        single_agent_scenario(plan.scenario, 4)
    r = quarter_turn()
    with pytest.raises(ValueError, match=r"shape \(K, 1, 2\) or \(K, 1, 4\)"):
        rotate_single_agent(r, plan.positions)
    with pytest.raises(ValueError, match="orthogonal"):
        rotate_single_agent(2 * r, plan.positions[:, :1])
    no_eps = cubic_plan(free_corners(), 51)
    with pytest.raises(ValueError, match="`eps` was not given"):
        validate_by_rotation(no_eps)


@pytest.mark.parametrize("share, matches", [(0.25, True), (1.0, False)])
def test_max_penalty_four_way_tie_gives_each_drone_a_quarter(share: float, matches: bool) -> None:
    """Why eps/4: at a rotated state the four drones tie in the published max penalty and
    its gradient splits equally, so the four-drone field is the single drone's at eps/4."""
    import jax
    import jax.numpy as jnp

    from planners.problem import ControlProblem

    four = make_scenario("four_agents")
    r = quarter_turn_of(four)
    with jax.enable_x64(True):
        p4 = ControlProblem.from_scenario(four)
        p1 = ControlProblem.from_scenario(single_agent_scenario(four))
        w, v = np.array([0.15, 0.16]), np.array([0.1, -0.05])  # 0.019 from the circle
        pw, pv = np.array([0.3, -0.2]), np.array([0.05, 0.02])
        x1, q1 = np.concatenate([w, v]), np.concatenate([pw, pv])
        rot = [np.linalg.matrix_power(r, i) for i in range(4)]
        x4 = np.concatenate([np.concatenate([m @ w for m in rot]),
                             np.concatenate([m @ v for m in rot])])
        q4 = np.concatenate([np.concatenate([m @ pw for m in rot]),
                             np.concatenate([m @ pv for m in rot])])
        eps, l = 4e-4, 4e-4
        # jitted: one compilation each, not one per operation
        dx4, dp4 = (np.asarray(a) for a in jax.jit(p4.hamiltonian_vector_field)(
            jnp.asarray(x4), jnp.asarray(q4), eps, l))
        dx1, dp1 = (np.asarray(a) for a in jax.jit(p1.hamiltonian_vector_field)(
            jnp.asarray(x1), jnp.asarray(q1), eps * share, l))
    want_p = np.concatenate([np.concatenate([m @ dp1[:2] for m in rot]),
                             np.concatenate([m @ dp1[2:] for m in rot])])
    want_x = np.concatenate([np.concatenate([m @ dx1[:2] for m in rot]),
                             np.concatenate([m @ dx1[2:] for m in rot])])
    np.testing.assert_allclose(dx4, want_x, atol=1e-14)
    assert np.allclose(dp4, want_p, atol=1e-12) == matches
