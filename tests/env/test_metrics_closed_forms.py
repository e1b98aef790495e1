"""Trajectory metrics against closed forms: cubic cost, clearance minima, terminal errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from tsymp_env import Scenario, make_scenario
from tsymp_env.metrics import (
    clearance_minima,
    collision_steps,
    finite_difference_cost,
    published_cost,
    terminal_errors,
    trajectory_metrics,
)


def cubic(scenario: Scenario, n: int):
    """Rest-to-rest cubic w(t) = w0 + dw (3 s^2 - 2 s^3), s = t / T, sampled n times."""
    T = scenario.horizon
    t = np.linspace(0.0, T, n)
    s = t / T
    dw = scenario.goals - scenario.starts
    w = scenario.starts[None] + dw[None] * (3 * s**2 - 2 * s**3)[:, None, None]
    v = dw[None] * (6 * s * (1 - s) / T)[:, None, None]
    return t, w, v


@pytest.mark.parametrize("name", ["room_swap", "four_agents", "swarm3d"])
def test_cubic_cost_against_closed_form(name):
    s = make_scenario(name).replace(velocity_cost=0.0)
    t, w, v = cubic(s, 2001)
    exact = np.sum(6.0 * np.sum((s.goals - s.starts) ** 2, -1) / s.horizon**3)
    m = trajectory_metrics(s, t, w, v)
    assert m["cost_true"] == pytest.approx(exact, rel=1e-3)
    # The published method reads a few percent low (forward differences on a 200-grid).
    assert -0.04 < m["cost"] / exact - 1 < -0.01
    assert published_cost(t, w, 0.0) == m["cost"]


def test_cost_with_drag_and_velocity_cost_against_quadrature():
    s = make_scenario("single_obstacle", drag=2.0).replace(velocity_cost=0.5)
    T, dw = s.horizon, (s.goals - s.starts)[0]

    def rate(t):
        x = t / T
        v = dw * 6 * x * (1 - x) / T
        u = dw * 6 * (1 - 2 * x) / T**2 + 2.0 * v * np.abs(v)
        return 0.5 * u @ u + 0.25 * v @ v

    exact = quad(rate, 0.0, T, epsabs=1e-13, epsrel=1e-12)[0]
    t, w, _ = cubic(s, 4001)
    assert finite_difference_cost(t, w, 2.0, 0.5) == pytest.approx(exact, rel=1e-3)


def test_clearance_minima_of_a_close_pass():
    s = Scenario(name="pass", dim=2, horizon=1.0, radius=0.05,
                 room=[[-1.0, 1.0], [-1.0, 1.0]], starts=[[-0.5, 0.1], [0.5, -0.1]],
                 goals=[[0.5, 0.1], [-0.5, -0.1]], obstacles=())
    t = np.linspace(0.0, 1.0, 101)
    x = -0.5 + t
    w = np.stack([np.stack([x, np.full_like(x, 0.1)], -1),
                  np.stack([-x, np.full_like(x, -0.1)], -1)], axis=1)
    m = clearance_minima(s, w)
    assert m["min_pair_clearance"] == pytest.approx(0.2 - 0.1, abs=1e-6)  # at t = 0.5
    assert m["min_wall_clearance"] == pytest.approx(1.0 - 0.5 - 0.05, abs=1e-6)
    assert m["min_obstacle_clearance"] is None  # no obstacles
    assert m["min_clearance"] == m["min_pair_clearance"]
    assert collision_steps(s, w) == 0
    closer = w * np.array([1.0, 0.2])  # the lanes at y = +/-0.02: overlap near t = 0.5
    assert clearance_minima(s, closer)["min_pair_clearance"] == pytest.approx(-0.06, abs=1e-6)
    n_overlap = int(np.sum(np.hypot(2 * (-0.5 + t), 0.04) < 0.1))
    assert collision_steps(s, closer) == 2 * n_overlap  # both drones, each such time


def test_no_walls_reads_none_and_obstacle_minimum():
    s = make_scenario("swarm3d")
    t, w, v = cubic(s, 50)
    m = trajectory_metrics(s, t, w, v)
    assert m["min_wall_clearance"] is None
    assert m["min_obstacle_clearance"] is not None
    assert m["terminal_error"] == pytest.approx(0.0, abs=1e-9)
    assert m["terminal_velocity_error"] == pytest.approx(0.0, abs=1e-9)


def test_terminal_errors():
    s = make_scenario("four_agents")
    final = s.goals + np.array([[0.3, 0.4], [0, 0], [0, 0], [0, 0]])
    vel = np.zeros((4, 2))
    vel[2] = [0.0, 2.0]
    e = terminal_errors(s, final, vel)
    assert e == {"terminal_error": pytest.approx(0.5), "terminal_velocity_error": 2.0}


def test_metrics_reject_bad_input():
    s = make_scenario("four_agents")
    t, w, v = cubic(s, 10)
    with pytest.raises(ValueError, match=r"`times` must be strictly increasing"):
        trajectory_metrics(s, t[::-1], w, v)
    with pytest.raises(ValueError, match=r"`positions` must have shape \(K, 4, 2\)"):
        trajectory_metrics(s, t, w[:, :2], v[:, :2])
