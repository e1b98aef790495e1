"""The optimised bump guess (planners.guesses.optimised): reference costs and clearances."""

import numpy as np
import pytest

from planners.guesses.optimised import CLEAR_START_LEVELS, optimised_offsets
from planners.guesses.paths import bump_basis, bump_paths, roundabout_offsets
from tsymp_env.geometry import clearances_numpy
from tsymp_env.scenario import Box, Circle, Scenario


def _ends(s):
    return s.starts, s.goals, s.start_velocities, s.goal_velocities


def _solve(s, **options):
    return optimised_offsets(*_ends(s), s.horizon, s.geometry(), s.radius, drag=s.drag,
                             velocity_cost=s.velocity_cost, **options)


def _least(s, offsets, samples):
    w = bump_paths(*_ends(s), s.horizon, np.linspace(0.0, 1.0, samples), offsets)[0]
    c = [clearances_numpy(wk, s.geometry(), s.radius) for wk in w]
    return min(min(x[key].min(initial=np.inf) for key in ("pairs", "obstacles", "walls"))
               for x in c)


def _cost(s, offsets, samples=4001):
    """1/2 int |u|^2 of the bump paths (no drag, no velocity cost), trapezoid rule."""
    from planners.guesses.paths import hermite_paths

    tau = np.linspace(0.0, 1.0, samples)
    offsets = offsets[None] if offsets.ndim == 2 else offsets
    a = hermite_paths(*_ends(s), s.horizon, tau, derivatives=2)[2]
    a = a + np.einsum("jk,jmd->kmd", bump_basis(tau, offsets.shape[0], s.horizon, 2), offsets)
    return 0.5 * np.trapezoid(np.sum(a**2, axis=(1, 2)), tau * s.horizon)


def test_bump_shapes_and_their_derivatives_vanish_at_both_ends():
    tau = np.linspace(0.0, 1.0, 40001)
    b, db, ddb = (bump_basis(tau, 5, 7.0, order) for order in range(3))
    t = 7.0 * tau
    np.testing.assert_allclose(np.gradient(b, t, axis=1)[:, 1:-1], db[:, 1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(db, t, axis=1)[:, 1:-1], ddb[:, 1:-1], atol=1e-6)
    np.testing.assert_allclose(b[:, [0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(db[:, [0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(b[0], np.sin(np.pi * tau) ** 2, atol=1e-15)
    with pytest.raises(ValueError, match="`order` must be 0, 1 or 2"):
        bump_basis(tau, 2, 7.0, 3)


def test_without_interactions_the_guess_is_the_straight_cubic_at_its_cost():
    # Two drones far apart, no drag: the rest-to-rest cubic is the least-energy path,
    # cost 6 |d|^2 / T^3 each; from a large start the optimiser must come back to it.
    s = Scenario(name="far", dim=2, horizon=8.0, radius=0.02,
                 starts=np.array([[0.0, 0.0], [0.0, 5.0]]),
                 goals=np.array([[1.0, 0.0], [1.5, 5.0]]))
    start = 0.3 * np.ones((2, 2))
    g = _solve(s, start=start, shapes=3)
    bound = 6.0 * (1.0**2 + 1.5**2) / 8.0**3
    assert g.cost == pytest.approx(bound, rel=1e-4)
    np.testing.assert_allclose(g.offsets, 0.0, atol=1e-3)


def test_a_head_on_swap_keeps_the_margin_and_costs_no_more_than_its_clear_start():
    s = Scenario(name="swap", dim=2, horizon=10.0, radius=0.02,
                 room=np.array([[-1.0, 1.0], [-1.0, 1.0]]),
                 starts=np.array([[-0.5, 0.0], [0.5, 0.0], [0.0, -0.5], [0.0, 0.5]]),
                 goals=np.array([[0.5, 0.0], [-0.5, 0.0], [0.0, 0.5], [0.0, -0.5]]))
    start = roundabout_offsets(s.starts, s.goals, 0.3)
    start_least = _least(s, start, 201)
    assert start_least > 0.01  # the roundabout start is clear (zero penalty)
    g = _solve(s, start=start, shapes=4, margin=0.01)
    assert g.min_clearance >= 0.01 - 1e-3
    assert _least(s, g.offsets, 201) == pytest.approx(g.min_clearance, abs=1e-9)
    assert g.cost == pytest.approx(_cost(s, g.offsets), rel=1e-3)
    assert g.cost < 0.9 * _cost(s, start)  # it lowered the cost of a start that kept clear
    straight = _solve(s, start=np.zeros((4, 2)), shapes=1, max_iter=1)
    assert straight.min_clearance < 0.0  # ... and the straight lines collide


def test_an_obstacle_on_the_straight_line_is_avoided():
    s = Scenario(name="pillar", dim=2, horizon=10.0, radius=0.05,
                 starts=np.array([[-1.0, 0.0]]), goals=np.array([[1.0, 0.0]]),
                 obstacles=(Circle(center=(0.0, 0.02), radius=0.2),))
    g = _solve(s, start=np.array([[0.0, -0.4]]), shapes=3, margin=0.01)
    assert g.min_clearance >= 0.01 - 1e-3
    assert _least(s, g.offsets, 201) >= 0.01 - 1e-3


def test_a_clear_start_round_a_thin_wall_stays_clear_at_the_clear_start_levels():
    # A slab 0.1 thick across the straight line, the start 0.9 below it (clear). From
    # weight 10 the cost pulls the path through the slab and the later levels leave it
    # there (measured: clearance -0.058); from 1e3 the path keeps round the slab's end.
    s = Scenario(name="slab", dim=2, horizon=10.0, radius=0.05,
                 starts=np.array([[-1.0, 0.0]]), goals=np.array([[1.0, 0.0]]),
                 obstacles=(Box(low=(-0.05, -0.8), high=(0.05, 0.8)),))
    start = np.array([[0.0, -0.9]])
    assert _least(s, start, 201) > 0.01
    g = _solve(s, start=start, shapes=3, margin=0.01, levels=CLEAR_START_LEVELS)
    assert g.min_clearance >= 0.01 - 1e-3
    assert _least(s, g.offsets, 201) >= 0.01 - 1e-3
    assert g.cost < _cost(s, start)
    assert _solve(s, start=start, shapes=3, margin=0.01).min_clearance < 0.0


def test_bad_arguments_are_refused():
    s = Scenario(name="one", dim=2, horizon=5.0, radius=0.02, starts=np.zeros((1, 2)),
                 goals=np.ones((1, 2)))
    with pytest.raises(ValueError, match="shapes"):
        _solve(s, shapes=0)
    with pytest.raises(ValueError, match="margin"):
        _solve(s, margin=0.0)
    with pytest.raises(ValueError, match=r"`start` must have shape \(1, 2\)"):
        _solve(s, start=np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"J <= 2"):
        _solve(s, start=np.zeros((3, 1, 2)), shapes=2)
    for levels in ((), (10.0, 1.0), (0.0, 1.0)):
        with pytest.raises(ValueError, match="`levels` must be positive and increasing"):
            _solve(s, levels=levels)
