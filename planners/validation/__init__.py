"""Independent checks of a plan: single shooting of the Hamiltonian BVP, the rotated check,
the four-drone symmetry checks."""

from planners.validation.rotated import RotationReport, validate_by_rotation
from planners.validation.shooting import (
    ShootingReport,
    ShootingSolution,
    solve_shooting,
    validate_by_shooting,
)
from planners.validation.symmetry import (
    SymmetryReport,
    min_pair_constraint,
    quarter_turn_symmetry,
    rotated_check,
    rotated_eps_scales,
    velocity_symmetry_error,
    warmup_symmetry,
)

__all__ = ["RotationReport", "ShootingReport", "ShootingSolution", "SymmetryReport",
           "min_pair_constraint", "quarter_turn_symmetry", "rotated_check", "rotated_eps_scales",
           "solve_shooting", "validate_by_rotation", "validate_by_shooting",
           "velocity_symmetry_error", "warmup_symmetry"]
