"""The quarter-turn symmetry checks of four-drone plans (planners.validation.symmetry)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from planners.guesses.closed_form import cubic_plan
from planners.tsympocnet.presets import preset
from planners.validation.rotated import quarter_turn_of
from planners.validation.symmetry import (
    QUARTER_TURN,
    min_pair_constraint,
    quarter_turn_symmetry,
    rotated_check,
    rotated_eps_scales,
    velocity_symmetry_error,
    warmup_symmetry,
)
from tsymp_env.builtins import make_scenario

CORNERS = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])


def rotating_solution(twist: float) -> tuple[np.ndarray, np.ndarray]:
    """Four drones related by quarter turns: each goes to the opposite corner on an arc."""
    t = np.linspace(0.0, 1.0, 101)[:, None]
    angle = np.pi * t * twist
    base = CORNERS[0] * (1 - 2 * t)  # straight through the centre
    bend = np.stack([np.cos(angle[:, 0]), np.sin(angle[:, 0])], -1) * 0.2 * np.sin(np.pi * t)
    w0 = base + bend
    w = np.stack([w0 @ np.linalg.matrix_power(QUARTER_TURN, i).T for i in range(4)], 1)
    return w, np.gradient(w, t[:, 0], axis=0)


def test_quarter_turn_maps_each_start_to_the_next() -> None:
    np.testing.assert_allclose(CORNERS @ QUARTER_TURN.T, np.roll(CORNERS, -1, axis=0))
    np.testing.assert_allclose(QUARTER_TURN, quarter_turn_of(make_scenario("four_agents")))


def test_symmetric_solution_is_detected() -> None:
    w, v = rotating_solution(1.0)
    out = quarter_turn_symmetry(w, v)
    assert out.symmetry_error < 1e-12 and out.same_turning_sense and out.symmetric_rotating


def test_one_pair_waiting_is_not_symmetric() -> None:
    w, v = rotating_solution(1.0)
    w = w.copy()
    w[:, 1::2] = w[np.clip(np.arange(len(w)) - 20, 0, None)][:, 1::2]  # drones 2, 4 lag behind
    out = quarter_turn_symmetry(w, np.gradient(w, axis=0))
    assert out.symmetry_error > 0.05 and not out.symmetric_rotating


def test_tolerance_decides_the_class() -> None:
    w, v = rotating_solution(1.0)
    w = w.copy()
    w[:, 0, 0] += 0.03  # drone 1 shifted by 3 cm in x: error 0.03 to its two neighbours
    out = quarter_turn_symmetry(w, v)
    assert out.symmetry_error == pytest.approx(0.03, abs=1e-12)
    assert out.symmetric_rotating
    assert not quarter_turn_symmetry(w, v, tolerance=0.02).symmetric_rotating


def test_straight_lines_are_symmetric_but_not_rotating() -> None:
    plan = cubic_plan(make_scenario("four_agents"), 101)  # straight through the centre
    out = quarter_turn_symmetry(plan.positions, plan.velocities)
    assert out.symmetry_error < 1e-12 and not out.same_turning_sense
    assert not out.symmetric_rotating


def test_velocity_symmetry_error_is_the_worst_drone() -> None:
    v0 = np.array([0.06, -0.14])
    sym = np.stack([np.linalg.matrix_power(QUARTER_TURN, i) @ v0 for i in range(4)])
    assert velocity_symmetry_error(sym) < 1e-15
    bent = sym.copy()
    bent[2] *= -1  # drone 3 reversed: |v3 - R v2| = |v4 - R v3| = 2 |v0|
    assert velocity_symmetry_error(np.stack([sym, bent])) == pytest.approx(
        2 * np.linalg.norm(v0), rel=1e-12)


def test_warmup_symmetry_reads_the_plans_warmup_velocities() -> None:
    v0 = np.array([0.06, -0.14])
    sym = np.stack([np.linalg.matrix_power(QUARTER_TURN, i) @ v0 for i in range(4)])
    plan = cubic_plan(make_scenario("four_agents"), 11)
    plan = plan._replace(meta=plan.meta.replace(warmup_velocities=[sym.ravel().tolist()] * 2))
    assert warmup_symmetry(plan) < 1e-12
    bent = sym.copy()
    bent[2] *= -1
    plan = plan._replace(meta=plan.meta.replace(warmup_velocities=[bent.ravel().tolist()] * 2))
    assert warmup_symmetry(plan) == pytest.approx(2 * np.linalg.norm(v0), rel=1e-12)
    assert warmup_symmetry(plan._replace(meta=plan.meta.replace(warmup_velocities=None))) is None


@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_min_pair_constraint_of_a_plan(margin: float) -> None:
    plan = cubic_plan(make_scenario("four_agents"), 11, margin=margin)
    w = plan.positions
    i, j = np.triu_indices(4, 1)
    want = np.min(np.linalg.norm(w[:, i] - w[:, j], axis=-1)) - 2 * (0.05 + margin)
    assert min_pair_constraint(plan) == pytest.approx(want, rel=1e-12)
    # The straight lines all meet at the centre at mid-flight: an overlap of 2 radii.
    assert min_pair_constraint(plan) == pytest.approx(-2 * (0.05 + margin), abs=1e-12)


def test_rotated_eps_scales_follow_the_penalty() -> None:
    base = preset("published-four_agents")
    assert base.penalty == "max" and list(rotated_eps_scales(base)) == [1.0, 0.25]
    assert list(rotated_eps_scales(base.replace(penalty="sum", penalty_cutoff=0.1))) == [1.0]
    assert list(rotated_eps_scales(preset("fast-four_agents"))) == [1.0]


def test_rotated_eps_scales_rejects_an_unknown_penalty() -> None:
    class Other:
        penalty = "softmax"

    with pytest.raises(ValueError, match="no rotated validation rule for penalty 'softmax'"):
        rotated_eps_scales(Other())  # type: ignore[arg-type]


def _free_corners_plan():
    """four_agents without walls and obstacles: the cubic is the exact (LQ) solution."""
    scenario = dataclasses.replace(make_scenario("four_agents"), room=None, obstacles=(),
                                   velocity_cost=0.0, name="free_corners")
    plan = cubic_plan(scenario, 201)
    return plan._replace(meta=plan.meta.replace(eps=4e-4, l=4e-4))


def test_rotated_check_agrees_with_an_exact_plan_and_not_with_a_bent_one() -> None:
    plan = _free_corners_plan()
    row = rotated_check(plan, 1.0, "exact")
    assert row["agrees"] and row["converged"] and row["max_position_gap"] < 1e-8
    assert row["eps_scale"] == 1.0 and row["eps_meaning"] == "exact"
    assert row["eps"] == pytest.approx(4e-4) and len(row["agent_gaps"]) == 4
    positions = plan.positions.copy()
    positions[:, 2, 0] += 0.01 * np.sin(np.pi * plan.times / plan.scenario.horizon)
    bent = plan._replace(positions=positions)
    assert rotated_check(bent, 1.0)["max_position_gap"] == pytest.approx(0.01, abs=1e-6)
    assert rotated_check(bent, 1.0, gap_target=0.02)["agrees"]
    assert not rotated_check(bent, 1.0, gap_target=0.005)["agrees"]


@pytest.mark.parametrize("shape", [(11, 3, 2), (11, 4, 3), (4, 2)])
def test_wrong_shapes_are_rejected(shape: tuple[int, ...]) -> None:
    a = np.zeros(shape)
    with pytest.raises(ValueError, match=r"`positions` must have shape \(K, 4, 2\)"):
        quarter_turn_symmetry(a, a)
    if len(shape) == 3:
        with pytest.raises(ValueError, match=r"`v` must have shape \(\.\.\., 4, 2\)"):
            velocity_symmetry_error(a)
