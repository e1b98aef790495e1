"""A damped Newton method for square or least-squares systems F(x) = 0.

:func:`damped_newton` is the one Newton iteration of the validators. Each iteration
linearises F at x (F(x), J(x)), takes the least-squares Newton step d solving
J d = -F (``numpy.linalg.lstsq``, so a singular or rectangular J gives the
minimum-norm step), and backtracks along it (Armijo's rule on the residual norm):
the first alpha in 1, 1/2, 1/4, ... >= `min_step` with

    |F(x + alpha d)| < (1 - armijo alpha) |F(x)|

is accepted. The iteration ends when |F(x)| <= `tol` (converged), after
`max_iterations` iterations, when no step length descends (stalled: a singular
Jacobian pointing nowhere, or a non-smooth F), or when F or J cannot be evaluated
(the callables return None). The outcome is returned as a status, never raised.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = ["NEWTON_STATUSES", "NewtonResult", "damped_newton"]

NEWTON_STATUSES = ("converged", "max_iterations", "stalled", "residual_failed",
                   "linearization_failed")


class NewtonResult(NamedTuple):
    """Outcome of :func:`damped_newton`.

    Attributes:
        x: The last accepted iterate (the start if none was accepted).
        status: One of :data:`NEWTON_STATUSES`: "converged" (|F| <= tol),
            "max_iterations", "stalled" (no step length in the backtracking
            descended), "residual_failed" (F could not be evaluated at the start),
            "linearization_failed" (F and J could not be evaluated at an iterate).
        residual_norm: |F(x)| (Euclidean) at `x`; inf if F failed at the start.
        initial_residual_norm: |F| at the start; inf if F failed there.
        iterations: Newton steps computed (an iteration whose backtracking stalls counts).
        residual_norms: |F| at the start and after each accepted step.
        step_lengths: The accepted alpha of each accepted step.
    """

    x: np.ndarray
    status: str
    residual_norm: float
    initial_residual_norm: float
    iterations: int
    residual_norms: tuple[float, ...]
    step_lengths: tuple[float, ...]

    @property
    def converged(self) -> bool:
        """Whether |F(x)| <= tol was reached."""
        return self.status == "converged"


Residual = Callable[[np.ndarray], "np.ndarray | None"]
Linearization = Callable[[np.ndarray], "tuple[np.ndarray, np.ndarray] | None"]


def _check(x0: np.ndarray, tol: float, max_iterations: int, armijo: float,
           min_step: float) -> None:
    if x0.ndim != 1 or x0.size == 0:
        raise ValueError(f"`x0` must be a non-empty 1-D array, got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise ValueError(f"`x0` must be finite, got {x0.tolist()!r}")
    for name, value, unit in (("tol", tol, False), ("armijo", armijo, True),
                              ("min_step", min_step, True)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
            raise TypeError(f"`{name}` must be a number, got {value!r}")
        if unit and not 0.0 < value <= 1.0:
            raise ValueError(f"`{name}` must be in (0, 1], got {value!r}")
        if not unit and not 0.0 < value < math.inf:
            raise ValueError(f"`{name}` must be a finite number > 0, got {value!r}")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, int):
        raise TypeError(f"`max_iterations` must be an int, got {max_iterations!r}")
    if max_iterations < 0:
        raise ValueError(f"`max_iterations` must be >= 0, got {max_iterations!r}")


def damped_newton(residual: Residual, linearize: Linearization, x0: np.ndarray, *,
                  tol: float, max_iterations: int, armijo: float = 1e-4,
                  min_step: float = 1.0 / 1024) -> NewtonResult:
    """Solves F(x) = 0 from `x0` by Newton steps with Armijo backtracking (see the module).

    Args:
        residual: x -> F(x), shape (m,), or None where F cannot be evaluated.
        linearize: x -> (F(x), J(x)) with J of shape (m, n), or None where it fails.
            Its F gives the step; the norms (tests and history) come from `residual`.
        x0: The start, shape (n,), finite.
        tol: Convergence threshold on |F(x)| (Euclidean), > 0.
        max_iterations: Newton iterations at most (0: only evaluate F at `x0`).
        armijo: Sufficient-decrease constant c in (0, 1].
        min_step: Smallest step length tried, in (0, 1].

    Returns:
        The :class:`NewtonResult` (its status says why the iteration ended).

    Raises:
        TypeError: If `residual` or `linearize` is not callable, or an option is not a number.
        ValueError: On a non-finite or non-1-D `x0`, an option out of range, or a
            Jacobian whose shape is not (len(F), len(x)).
    """
    for name, fn in (("residual", residual), ("linearize", linearize)):
        if not callable(fn):
            raise TypeError(f"`{name}` must be callable, got {fn!r}")
    x = np.asarray(x0, dtype=np.float64)
    _check(x, tol, max_iterations, armijo, min_step)
    first = residual(x)
    if first is None:
        return NewtonResult(x, "residual_failed", math.inf, math.inf, 0, (), ())
    initial = norm = float(np.linalg.norm(first))
    norms, lengths = [norm], []
    iterations, status = 0, "max_iterations"
    while norm > tol and iterations < max_iterations:
        out = linearize(x)
        if out is None:
            status = "linearization_failed"
            break
        r, jac = out
        if np.shape(jac) != (np.size(r), x.size):
            raise ValueError(f"the Jacobian must have shape ({np.size(r)}, {x.size}) (len(F), "
                             f"len(x)), got {np.shape(jac)}")
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        iterations += 1
        alpha, accepted = 1.0, False
        while alpha >= min_step:
            trial = residual(x + alpha * step)
            if trial is not None and np.linalg.norm(trial) < (1.0 - armijo * alpha) * norm:
                x, norm = x + alpha * step, float(np.linalg.norm(trial))
                norms.append(norm)
                lengths.append(alpha)
                accepted = True
                break
            alpha *= 0.5
        if not accepted:
            status = "stalled"
            break
    if norm <= tol:
        status = "converged"
    return NewtonResult(x, status, norm, initial, iterations, tuple(norms), tuple(lengths))
