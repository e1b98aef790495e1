"""The timing of the guesses: the cubic Hermite basis and its rest-to-rest profile.

On normalised time tau = t / T in [0, 1] the cubic Hermite basis is

    h00 = 2 tau^3 - 3 tau^2 + 1,   h10 = tau^3 - 2 tau^2 + tau,
    h01 = 3 tau^2 - 2 tau^3,       h11 = tau^3 - tau^2,

and h01 is the rest-to-rest profile s(tau) = 3 tau^2 - 2 tau^3: from 0 to 1 with zero
slope at both ends. The Hermite paths (:func:`planners.guesses.hermite_paths`) weigh the
boundary states with the basis; the grid routes (:func:`planners.guesses.route_states`
and the IPOPT baseline's grid guess) cover their arc length as s(tau).
"""

from __future__ import annotations

import numpy as np

__all__ = ["hermite_basis", "rest_to_rest"]


def rest_to_rest(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rest-to-rest profile s(tau) = 3 tau^2 - 2 tau^3 and its slope ds/dtau.

    Args:
        tau: Normalised times t / T, any shape.

    Returns:
        s and ds/dtau = 6 tau - 6 tau^2, each of the shape of `tau`.
    """
    tau = np.asarray(tau, np.float64)
    return 3 * tau**2 - 2 * tau**3, 6 * tau - 6 * tau**2


def hermite_basis(tau: np.ndarray, order: int = 0) -> tuple[np.ndarray, ...]:
    """The `order`-th derivative in tau of the cubic Hermite basis (h00, h10, h01, h11).

    Args:
        tau: Normalised times t / T, any shape.
        order: Derivative order, 0 to 3.

    Returns:
        Four arrays of the shape of `tau`: the weights of w0, T v0, wT and T vT.

    Raises:
        ValueError: If `order` is not 0, 1, 2 or 3.
    """
    t = np.asarray(tau, np.float64)
    s, ds = rest_to_rest(t)
    if order == 0:
        return -s + 1, t**3 - 2 * t**2 + t, s, t**3 - t**2
    if order == 1:
        return -ds, 3 * t**2 - 4 * t + 1, ds, 3 * t**2 - 2 * t
    if order == 2:
        return 12 * t - 6, 6 * t - 4, -12 * t + 6, 6 * t - 2
    if order == 3:
        one = np.ones_like(t)
        return 12 * one, 6 * one, -12 * one, 6 * one
    raise ValueError(f"`order` must be 0, 1, 2 or 3, got {order!r}")
