"""Symmetry checks of four-drone plans: the quarter-turn symmetry and the rotating class.

The paper's four-agent problem (``four_agents``: four drones corner to corner round a
circle) is invariant under the quarter turn R that maps drone i's boundary states to
drone i+1's. Its best known solution is the *symmetric rotating* one: drone i+1's path
is R times drone i's, and all four turn the same way round the centre. These functions
measure how close a plan is to that class and how the rotated single-drone validation
(:func:`planners.validation.validate_by_rotation`) applies to it:

- :func:`quarter_turn_symmetry`: the symmetry error max |w_{i+1} - R w_i| and the
  turning sense at mid-flight; :data:`ROTATING_TOLERANCE` is the class's criterion;
- :func:`velocity_symmetry_error` and :func:`warmup_symmetry`: the same error of
  velocity vectors, and of the first-order warm-up's boundary velocities;
- :func:`min_pair_constraint`: the least pair constraint h over the plan's times;
- :func:`rotated_eps_scales` and :func:`rotated_check`: the eps factors at which the
  rotated validation is exact for a penalty, and that validation as a table row.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from planners.plan import Plan
from planners.tsympocnet.config import TSympOCNetConfig
from planners.validation.rotated import quarter_turn, validate_by_rotation

__all__ = ["QUARTER_TURN", "ROTATING_TOLERANCE", "SymmetryReport", "min_pair_constraint",
           "quarter_turn_symmetry", "rotated_check", "rotated_eps_scales",
           "velocity_symmetry_error", "warmup_symmetry"]

QUARTER_TURN = quarter_turn(-1)  # (x, y) -> (y, -x), clockwise: four_agents' drone i -> i+1
ROTATING_TOLERANCE = 0.05  # symmetry error below which a same-sense plan is "rotating"


class SymmetryReport(NamedTuple):
    """How close a four-drone trajectory is to the symmetric rotating class.

    Attributes:
        symmetry_error: max over times and drones of |w_{i+1} - R w_i|.
        same_turning_sense: Whether all four drones turn the same way round the centre
            at mid-flight (the sign of w x v).
        symmetric_rotating: Both: error below :data:`ROTATING_TOLERANCE` and one sense.
    """

    symmetry_error: float
    same_turning_sense: bool
    symmetric_rotating: bool


def _four_drones(name: str, a: Any, leading: int | None) -> np.ndarray:
    a = np.asarray(a, np.float64)
    if a.shape[-2:] != (4, 2) or (leading is not None and a.ndim != leading + 2):
        want = "(..., 4, 2)" if leading is None else "(K, 4, 2)"
        raise ValueError(f"`{name}` must have shape {want} (four 2-D drones), got {a.shape}")
    return a


def quarter_turn_symmetry(positions: np.ndarray, velocities: np.ndarray, *,
                          tolerance: float = ROTATING_TOLERANCE) -> SymmetryReport:
    """Quarter-turn symmetry error and turning sense of a four-drone trajectory.

    Args:
        positions: Positions, shape (K, 4, 2).
        velocities: Velocities, shape (K, 4, 2).
        tolerance: Largest symmetry error of a symmetric rotating trajectory.

    Returns:
        The :class:`SymmetryReport`.

    Raises:
        ValueError: If an array is not of shape (K, 4, 2).
    """
    positions = _four_drones("positions", positions, 1)
    velocities = _four_drones("velocities", velocities, 1)
    rotated = positions @ QUARTER_TURN.T
    error = float(np.max(np.linalg.norm(np.roll(positions, -1, axis=1) - rotated, axis=-1)))
    mid = len(positions) // 2
    w, v = positions[mid], velocities[mid]
    spin = w[:, 0] * v[:, 1] - w[:, 1] * v[:, 0]
    same_sense = bool(np.all(spin > 0) or np.all(spin < 0))
    return SymmetryReport(error, same_sense, bool(error < tolerance and same_sense))


def velocity_symmetry_error(v: np.ndarray) -> float:
    """max_i |v_{i+1} - R v_i| over four drones' vectors `v`, shape (..., 4, 2).

    Raises:
        ValueError: If `v` is not of shape (..., 4, 2).
    """
    v = _four_drones("v", v, None)
    return float(np.max(np.linalg.norm(np.roll(v, -1, axis=-2) - v @ QUARTER_TURN.T, axis=-1)))


def warmup_symmetry(plan: Plan) -> float | None:
    """max_i |v_{i+1} - R v_i| of the warm-up's boundary velocities (None without warm-up).

    The first-order warm-up fixes the Newtonian problem's first boundary velocities, so
    a symmetric rotating warm-up is what steers the main phase to the symmetric solution.
    """
    warm = plan.meta.warmup_velocities
    if not warm:
        return None
    return velocity_symmetry_error(np.reshape(warm, (2, 4, 2)))  # (t = 0, T), drones, xy


def min_pair_constraint(plan: Plan) -> float:
    """min over the plan's times of the pair constraints h (radius inflated by the margin).

    h = |w_i - w_j| - 2 (radius + margin): negative where two drones overlap.
    """
    radius = plan.scenario.radius + plan.margin
    w = np.asarray(plan.positions, np.float64)
    i, j = np.triu_indices(w.shape[1], 1)
    return float(np.min(np.linalg.norm(w[:, i] - w[:, j], axis=-1) - 2.0 * radius))


def rotated_eps_scales(cfg: TSympOCNetConfig) -> dict[float, str]:
    """The eps factors of the rotated validation for `cfg`'s penalty, each with its meaning.

    "max": the paper's literal eps, and eps/4, the exact one for a symmetric plan (the
    four drones tie in the max and share its force; see
    :mod:`planners.validation.rotated`). "sum": every drone feels its own constraints
    at the full eps, so while the pairs stay beyond the cut-off the four-drone problem
    separates and eps (not eps/4) is exact; eps/4 would be the wrong problem.

    Raises:
        ValueError: If the penalty is neither "max" nor "sum".
    """
    if cfg.penalty == "max":
        return {1.0: "paper's recipe (final eps); not exact under the max penalty's tie",
                0.25: "exact for a symmetric plan under the max penalty (four-way tie)"}
    if cfg.penalty == "sum":
        return {1.0: "exact under the sum penalty while every pair is beyond the cut-off"}
    raise ValueError(f"no rotated validation rule for penalty {cfg.penalty!r}")


def rotated_check(plan: Plan, eps_scale: float, meaning: str = "", *,
                  gap_target: float = 1e-2) -> dict[str, Any]:
    """The paper's validation as a table row: one drone shot round the circle without the
    pair constraints, rotated by quarter turns, against the plan.

    Args:
        plan: A four-drone plan of a quarter-turn invariant scenario.
        eps_scale: Factor on the plan's final eps (see :func:`rotated_eps_scales`).
        meaning: What that factor means, copied into the row.
        gap_target: Largest position gap at which the validation "agrees".

    Returns:
        The :class:`planners.validation.RotationReport`'s numbers as a JSON-ready dict,
        with ``agrees``: converged and the max position gap below `gap_target`.
    """
    rep = validate_by_rotation(plan, eps_scale=eps_scale)
    return {"eps_scale": eps_scale, "eps_meaning": meaning, "converged": rep.converged,
            "max_position_gap": rep.max_position_gap,
            "agent_gaps": rep.agent_gaps.tolist(), "plan_asymmetry": rep.plan_asymmetry,
            "segments": rep.segments, "residual_norm": rep.residual_norm,
            "initial_residual_norm": rep.initial_residual_norm, "iterations": rep.iterations,
            "eps": rep.eps, "l": rep.l, "four_times_single_cost": 4 * rep.single_cost,
            "runtime_s": rep.runtime_s, "message": rep.message,
            "agrees": bool(rep.converged and rep.max_position_gap < gap_target)}
