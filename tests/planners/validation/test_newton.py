"""Damped Newton: quadratic convergence, damping of an overshooting step, statuses, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from planners.validation.newton import NEWTON_STATUSES, damped_newton


def circle_line(x: np.ndarray) -> np.ndarray:
    """x0^2 + x1^2 = 4 and x0 = x1: root (sqrt 2, sqrt 2), regular Jacobian there."""
    return np.array([x[0] ** 2 + x[1] ** 2 - 4.0, x[0] - x[1]])


def circle_line_lin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return circle_line(x), np.array([[2 * x[0], 2 * x[1]], [1.0, -1.0]])


def arctan_lin(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.arctan(x), np.array([[1.0 / (1.0 + x[0] ** 2)]])


def test_smooth_system_converges_quadratically() -> None:
    result = damped_newton(circle_line, circle_line_lin, np.array([3.0, 0.5]), tol=1e-13,
                           max_iterations=20)
    assert result.status == "converged" and result.converged
    np.testing.assert_allclose(result.x, [np.sqrt(2.0), np.sqrt(2.0)], atol=1e-13)
    norms = np.array(result.residual_norms)
    assert norms[0] == result.initial_residual_norm and norms[-1] == result.residual_norm
    assert len(norms) == result.iterations + 1 and np.all(np.diff(norms) < 0)
    # near the root (above rounding, 1e-14): full steps and r_{k+1} <= C r_k^2 (quadratic)
    close = [k for k in range(len(norms) - 1) if norms[k] < 0.1 and norms[k + 1] > 1e-14]
    assert len(close) >= 2
    assert all(norms[k + 1] <= 10.0 * norms[k] ** 2 for k in close)
    assert all(result.step_lengths[k] == 1.0 for k in close)


def test_backtracking_damps_an_overshooting_step() -> None:
    # Undamped Newton on arctan diverges from |x| > 1.39: x -> x - (1 + x^2) arctan(x).
    x0 = np.array([2.0])
    full = x0 - (1 + x0**2) * np.arctan(x0)
    assert abs(np.arctan(full[0])) > abs(np.arctan(x0[0]))  # the full step overshoots
    result = damped_newton(np.arctan, arctan_lin, x0, tol=1e-12, max_iterations=30)
    assert result.converged and abs(result.x[0]) < 1e-12
    assert result.step_lengths[0] < 1.0  # the first step was shortened
    # With full steps only (min_step = 1) the same start cannot descend at all.
    undamped = damped_newton(np.arctan, arctan_lin, x0, tol=1e-12, max_iterations=30,
                             min_step=1.0)
    assert undamped.status == "stalled" and undamped.x[0] == 2.0


def test_singular_jacobian_stalls_with_status() -> None:
    # x^2 + 1 has no root; at x = 0 the Jacobian is 0 and the least-squares step is 0.
    result = damped_newton(lambda x: x**2 + 1.0, lambda x: (x**2 + 1.0, np.array([[2 * x[0]]])),
                           np.array([0.0]), tol=1e-8, max_iterations=10)
    assert result.status == "stalled" and not result.converged
    assert result.iterations == 1 and result.x[0] == 0.0 and result.residual_norm == 1.0


def test_no_convergence_reports_max_iterations() -> None:
    # exp(x) = 0 has no root; every Newton step x - 1 lowers the residual by e.
    result = damped_newton(np.exp, lambda x: (np.exp(x), np.array([[np.exp(x[0])]])),
                           np.array([0.0]), tol=1e-12, max_iterations=3)
    assert result.status == "max_iterations" and result.iterations == 3
    np.testing.assert_allclose(result.x, [-3.0])
    np.testing.assert_allclose(result.residual_norms, np.exp(-np.arange(4.0)))
    assert set(NEWTON_STATUSES) >= {"converged", "stalled", "max_iterations"}


def test_failed_evaluations_are_statuses() -> None:
    start = damped_newton(lambda x: None, circle_line_lin, np.array([1.0, 0.0]), tol=1e-8,
                          max_iterations=5)
    assert start.status == "residual_failed" and start.residual_norm == np.inf
    assert start.iterations == 0
    lin = damped_newton(circle_line, lambda x: None, np.array([1.0, 0.0]), tol=1e-8,
                        max_iterations=5)
    assert lin.status == "linearization_failed" and lin.iterations == 0
    np.testing.assert_array_equal(lin.x, [1.0, 0.0])
    # max_iterations = 0 only evaluates the start
    zero = damped_newton(circle_line, circle_line_lin, np.array([1.0, 0.0]), tol=1e-8,
                         max_iterations=0)
    assert zero.status == "max_iterations" and zero.iterations == 0
    assert zero.residual_norm == pytest.approx(np.linalg.norm(circle_line(np.array([1.0, 0.0]))))


@pytest.mark.parametrize("kwargs, error, match", [
    ({"x0": np.ones((2, 1))}, ValueError, "`x0` must be a non-empty 1-D"),
    ({"x0": np.array([1.0, np.nan])}, ValueError, "`x0` must be finite"),
    ({"tol": 0.0}, ValueError, "`tol` must be a finite number > 0"),
    ({"tol": "1e-8"}, TypeError, "`tol` must be a number"),
    ({"max_iterations": -1}, ValueError, "`max_iterations` must be >= 0"),
    ({"max_iterations": 2.0}, TypeError, "`max_iterations` must be an int"),
    ({"armijo": 1.5}, ValueError, r"`armijo` must be in \(0, 1\]"),
    ({"min_step": 0.0}, ValueError, r"`min_step` must be in \(0, 1\]"),
    ({"residual": 3.0}, TypeError, "`residual` must be callable"),
])
def test_bad_input_raises_clear_errors(kwargs: dict, error: type, match: str) -> None:
    args = {"residual": circle_line, "linearize": circle_line_lin, "x0": np.array([1.0, 0.0]),
            "tol": 1e-8, "max_iterations": 5, **kwargs}
    with pytest.raises(error, match=match):
        damped_newton(args.pop("residual"), args.pop("linearize"), args.pop("x0"), **args)


def test_jacobian_of_the_wrong_shape_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"Jacobian must have shape \(2, 2\)"):
        damped_newton(circle_line, lambda x: (circle_line(x), np.eye(3)), np.array([1.0, 0.0]),
                      tol=1e-8, max_iterations=5)
