"""The guesses' timing: the cubic Hermite basis, its rest-to-rest profile, the cubic plan."""

from __future__ import annotations

import numpy as np
import pytest

from planners.guesses.closed_form import cubic_plan
from planners.guesses.paths import hermite_paths
from planners.guesses.timing import hermite_basis, rest_to_rest
from tsymp_env.builtins import make_scenario

TAU = np.linspace(0.0, 1.0, 2001)


def test_rest_to_rest_goes_from_0_to_1_at_rest_and_is_symmetric() -> None:
    s, ds = rest_to_rest(TAU)
    np.testing.assert_allclose([s[0], s[-1], ds[0], ds[-1]], [0, 1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-15)  # s(1 - tau) = 1 - s(tau)
    np.testing.assert_allclose(ds, np.gradient(s, TAU, edge_order=2), atol=1e-6)
    assert np.all(np.diff(s) > 0)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_each_basis_derivative_is_the_slope_of_the_one_before(order: int) -> None:
    low, high = hermite_basis(TAU, order - 1), hermite_basis(TAU, order)
    for f, df in zip(low, high):
        np.testing.assert_allclose(df, np.gradient(f, TAU, edge_order=2), atol=1e-5)


def test_basis_meets_the_hermite_conditions() -> None:
    h, dh = hermite_basis(np.array([0.0, 1.0])), hermite_basis(np.array([0.0, 1.0]), 1)
    # value 1 at its own end for h00 (t = 0) and h01 (t = 1); slope 1 for h10, h11
    np.testing.assert_array_equal(np.stack(h), [[1, 0], [0, 0], [0, 1], [0, 0]])
    np.testing.assert_array_equal(np.stack(dh), [[0, 0], [1, 0], [0, 0], [0, 1]])
    np.testing.assert_array_equal(hermite_basis(TAU)[2], rest_to_rest(TAU)[0])


def test_hermite_paths_derivatives_are_consistent_and_meet_the_ends() -> None:
    rng = np.random.default_rng(0)
    w0, wT, v0, vT = rng.normal(size=(4, 3, 2))
    T = 7.0
    w, v, a, j = hermite_paths(w0, wT, v0, vT, T, TAU, derivatives=3)
    t = TAU * T
    np.testing.assert_allclose(v, np.gradient(w, t, axis=0, edge_order=2), atol=1e-5)
    np.testing.assert_allclose(a, np.gradient(v, t, axis=0, edge_order=2), atol=1e-5)
    np.testing.assert_allclose(j, np.broadcast_to(j[:1], j.shape), atol=1e-12)  # a cubic
    np.testing.assert_allclose(np.stack([w[0], w[-1], v[0], v[-1]]),
                               np.stack([w0, wT, v0, vT]), atol=1e-12)
    w1, v1 = hermite_paths(w0, wT, v0, vT, T, TAU)
    np.testing.assert_array_equal(w1, w)
    np.testing.assert_array_equal(v1, v)


@pytest.mark.parametrize("derivatives", [0, 4])
def test_bad_orders_are_rejected(derivatives: int) -> None:
    with pytest.raises(ValueError, match=f"`derivatives` must be 1, 2 or 3, got {derivatives}"):
        hermite_paths(*np.zeros((4, 1, 2)), 1.0, TAU, derivatives=derivatives)
    with pytest.raises(ValueError, match=r"`order` must be 0, 1, 2 or 3, got 4"):
        hermite_basis(TAU, 4)


@pytest.mark.parametrize("drag", [0.0, 1.5])
def test_cubic_plan_is_dynamically_exact(drag: float) -> None:
    """u = w'' + k v |v|, and p_w = -u' = -w''' (constant) without drag."""
    plan = cubic_plan(make_scenario("four_agents", drag=drag), 2001)
    t = plan.times
    acc = np.gradient(plan.velocities, t, axis=0, edge_order=2)
    np.testing.assert_allclose(plan.controls, acc + drag * plan.velocities
                               * np.abs(plan.velocities), atol=1e-6)
    np.testing.assert_allclose(plan.velocities, np.gradient(plan.positions, t, axis=0,
                                                            edge_order=2), atol=1e-6)
    p_w = plan.costates[..., :2]
    jerk = np.gradient(acc, t, axis=0, edge_order=2)
    np.testing.assert_allclose(p_w[5:-5], -jerk[5:-5], atol=1e-5)
    np.testing.assert_allclose(plan.positions[[0, -1]],
                               np.stack([plan.scenario.starts, plan.scenario.goals]), atol=1e-12)
