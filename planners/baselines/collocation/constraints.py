"""CasADi expressions of the clearances of :mod:`tsymp_env.geometry`, for the IPOPT transcription.

Walls, segments and boxes are exact; pairs and circles (and segments) are constrained in
the smooth squared form g = (d^2 - R^2) / (2 R), which has the sign of the clearance
d - R, equals it to first order at contact and has no square root whose derivative blows
up at d = 0. Each formula is tested against :mod:`tsymp_env.geometry` numerically.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from tsymp_env.scenario import Scenario

__all__ = ["box_clearance", "circle_clearance", "circle_constraint", "pair_clearance",
           "pair_constraint", "segment_clearance", "segment_constraint", "wall_clearances_ca"]


def _casadi() -> Any:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import casadi
    except ImportError as err:
        raise ImportError("planners.baselines.collocation needs CasADi (IPOPT): install the "
                          "`ipopt` extra, e.g. `pip install -e \".[ipopt]\"`") from err
    return casadi


# ---------------------------------------------------------------- clearances (CasADi)
def _safe_sqrt(ca: Any, s: Any) -> Any:
    positive = s > 0
    return ca.if_else(positive, ca.sqrt(ca.if_else(positive, s, 1.0)), 0.0)


def pair_clearance(w_i: Any, w_j: Any, radius: float) -> Any:
    """Exact |w_i - w_j| - 2 C_d as a CasADi expression (vectors of shape (dim,))."""
    ca = _casadi()
    return _safe_sqrt(ca, ca.sumsqr(w_i - w_j)) - 2.0 * radius


def pair_constraint(w_i: Any, w_j: Any, radius: float) -> Any:
    """Smooth pair constraint (|w_i - w_j|^2 - R^2) / (2 R), R = 2 C_d (sign of the clearance)."""
    ca = _casadi()
    big = 2.0 * radius
    return (ca.sumsqr(w_i - w_j) - big**2) / (2.0 * big)


def circle_clearance(w: Any, center: np.ndarray, radius_o: float, radius: float) -> Any:
    """Exact |w - c| - C_o - C_d."""
    ca = _casadi()
    return _safe_sqrt(ca, ca.sumsqr(w - center)) - radius_o - radius


def circle_constraint(w: Any, center: np.ndarray, radius_o: float, radius: float) -> Any:
    """Smooth circle constraint (|w - c|^2 - R^2) / (2 R), R = C_o + C_d."""
    ca = _casadi()
    big = radius_o + radius
    return (ca.sumsqr(w - center) - big**2) / (2.0 * big)


def _segment_sq_distance(w: Any, start: np.ndarray, end: np.ndarray) -> Any:
    ca = _casadi()
    d = np.asarray(end, float) - np.asarray(start, float)
    dd = float(d @ d)
    s = ca.dot(w - start, d) / (dd if dd > 0 else 1.0)
    s = ca.fmin(ca.fmax(s, 0.0), 1.0)
    return ca.sumsqr(w - (start + s * d))


def segment_clearance(w: Any, start: np.ndarray, end: np.ndarray, half_width: float,
                      radius: float) -> Any:
    """Exact distance to the segment minus half-width minus C_d (round caps)."""
    ca = _casadi()
    return _safe_sqrt(ca, _segment_sq_distance(w, start, end)) - half_width - radius


def segment_constraint(w: Any, start: np.ndarray, end: np.ndarray, half_width: float,
                       radius: float) -> Any:
    """(dist^2 - R^2) / (2 R), R = half-width + C_d: the squared distance to a convex set
    is C^1, so this stays smooth enough for IPOPT at the caps."""
    big = half_width + radius
    return (_segment_sq_distance(w, start, end) - big**2) / (2.0 * big)


def box_clearance(w: Any, low: np.ndarray, high: np.ndarray, radius: float) -> Any:
    """Exact signed Euclidean distance to the box minus C_d (also used as the constraint)."""
    ca = _casadi()
    q = ca.fmax(low - w, w - high)
    outside = _safe_sqrt(ca, ca.sumsqr(ca.fmax(q, 0.0)))
    return outside + ca.fmin(ca.mmax(q), 0.0) - radius


def wall_clearances_ca(w: Any, room: np.ndarray, radius: float) -> list[Any]:
    """[w_a - low_a - C_d for each axis a] + [high_a - w_a - C_d for each axis a]."""
    dim = room.shape[0]
    return ([w[a] - room[a, 0] - radius for a in range(dim)]
            + [room[a, 1] - w[a] - radius for a in range(dim)])


def _obstacle_constraints(w: Any, scenario: Scenario, radius: float) -> list[Any]:
    g = scenario.geometry()
    out = [circle_constraint(w, c, r, radius) for c, r in zip(g.circle_centers, g.circle_radii)]
    out += [segment_constraint(w, a, b, hw, radius) for a, b, hw in
            zip(g.segment_starts, g.segment_ends, g.segment_half_widths)]
    out += [box_clearance(w, lo, hi, radius) for lo, hi in zip(g.box_lows, g.box_highs)]
    return out


def _rk4(x: Any, u: Any, h: Any, drag: float, half: int, substeps: int, abs_: Any) -> Any:
    """RK4 (zero-order hold) of w' = v, v' = u - k v|v| on stacked states (first `half` = w)."""
    def f(z: Any) -> Any:
        v = z[half:]
        return _vcat([v, u - drag * v * abs_(v)])

    def _vcat(parts: list[Any]) -> Any:
        if isinstance(x, np.ndarray):
            return np.concatenate(parts, axis=0)
        return _casadi().vertcat(*parts)

    if drag == 0:  # RK4 is exact for the double integrator; the closed form is a smaller graph
        v, w = x[half:], x[:half]
        return _vcat([w + h * v + 0.5 * h * h * u, v + h * u])
    step = h / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + 0.5 * step * k1)
        k3 = f(x + 0.5 * step * k2)
        k4 = f(x + step * k3)
        x = x + step / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
