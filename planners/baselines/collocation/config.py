"""Configuration and warm-start types of the IPOPT baseline."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from tsymp_env.checks import check_choice, check_float, check_int

__all__ = ["CollocationConfig", "CollocationWarmStart", "GUESSES"]

GUESSES = ("auto", "roundabout", "grid", "slots")


@dataclass(frozen=True, kw_only=True)
class CollocationConfig:
    """Settings of the IPOPT baseline.

    Args:
        n_intervals: Shooting intervals N (dt = T / N).
        margin: Radius inflation R >= 0 for the constraints (metrics use the true radius).
        time_limit: Wall-clock limit in seconds for all rounds together, or None.
        seed: 0 for the plain roundabout guess; > 0 randomises the bump sizes.
        roundabout: Bump amplitude, as a fraction of each drone's straight-line distance.
        guess: "roundabout", "grid" (`grid_path_guess`), "slots" (`slots_guess`) or
            "auto": the roundabout guess, with the grid path for each drone whose
            roundabout path crosses an obstacle.
        activation: A pair gets constraints in an interval where it comes within
            `activation` x 2 C_d of contact.
        buffer: Constraints are h >= buffer (absorbs IPOPT's tolerance and float32 checks).
        max_rounds: Most lazy-constraint rounds.
        tol: IPOPT `tol`.
        max_iter: IPOPT iterations per round.
        n_output: Points K of the returned plan's time grid.
        rk4_substeps: RK4 substeps per interval.
        verbose: Print IPOPT's log and the rounds.
    """

    n_intervals: int = 100
    margin: float = 0.0
    time_limit: float | None = None
    seed: int = 0
    roundabout: float = 0.25
    guess: str = "auto"
    activation: float = 1.5
    buffer: float = 1e-5
    max_rounds: int = 12
    tol: float = 1e-8
    max_iter: int = 3000
    n_output: int = 1001
    rk4_substeps: int = 1
    mumps_pivot_order: int = 5
    warm_start_duals: bool = True
    verbose: bool = False

    def __post_init__(self) -> None:
        for key, minimum in (("n_intervals", 1), ("max_rounds", 1), ("max_iter", 1),
                             ("rk4_substeps", 1), ("n_output", 3), ("seed", 0)):
            object.__setattr__(self, key, check_int(key, getattr(self, key), minimum=minimum))
        for key, exclusive in (("margin", False), ("roundabout", False), ("buffer", False),
                               ("activation", True), ("tol", True)):
            check_float(key, getattr(self, key), minimum=0, exclusive=exclusive)
        check_choice("guess", self.guess, GUESSES)
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f"`time_limit` must be > 0 seconds or None, got {self.time_limit!r}")


class CollocationWarmStart(NamedTuple):
    """A previous solution on its shooting grid (what `CollocationPlanner.plan` returns).

    Attributes:
        times: Node times, shape (N + 1,).
        states: Node states x = (positions, velocities), shape (N + 1, n).
        controls: Interval controls, shape (N, n_agents * dim).
    """

    times: np.ndarray
    states: np.ndarray
    controls: np.ndarray


# ---------------------------------------------------------------- dynamics (numpy/CasADi)
