"""Independent checks of a plan: single shooting of the Hamiltonian BVP, the rotated check."""

from planners.validation.rotated import RotationReport, validate_by_rotation
from planners.validation.shooting import (
    ShootingReport,
    ShootingSolution,
    solve_shooting,
    validate_by_shooting,
)

__all__ = ["RotationReport", "ShootingReport", "ShootingSolution", "solve_shooting",
           "validate_by_rotation", "validate_by_shooting"]
