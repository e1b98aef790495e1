"""LQR tracking of a plan."""

from __future__ import annotations

from typing import Any

import numpy as np

from planners.plan import Plan
from planners.policies.base import _PolicyBase, make_tracker
from planners.policies.observation import env_spec
from planners.policies.reference import check_plan_matches, spline_plan
from tsymp_env.checks import check_choice, check_float

__all__ = ["REFERENCES", "PlanTrackingPolicy"]

#: What the tracker follows: the plan's own states, or the spline through its positions.
REFERENCES = ("plan", "spline")


class PlanTrackingPolicy(_PolicyBase):
    """Closed loop: u = u_plan(t_k) - K_k (x - x_plan(t_k)), clipped to the action bound.

    K_k is the time-varying LQR gain of each drone (block diagonal, see
    :mod:`planners.policies.lqr`): the environment's RK4 step is linearised along the plan and
    the discrete Riccati recursion runs backward once, here in the constructor.

    Args:
        plan: The plan to track.
        env: The environment (checked against the plan; its dt and substeps are used).
        dt: Step length when no `env` is given (default T / 200).
        n_substeps: RK4 substeps when no `env` is given.
        q_position: LQR weight of the position error (per unit time).
        q_velocity: LQR weight of the velocity error.
        r: LQR weight of the control deviation.
        terminal_scale: Terminal weight Q_T = terminal_scale * diag(q_position, q_velocity).
        sampling: Feed-forward control sampling, as for `PlanReplayPolicy`.
        reference: ``"plan"`` (default) tracks the plan's positions, velocities and
            controls as they are. ``"spline"`` tracks
            :func:`~planners.policies.reference.spline_plan`: the clamped cubic spline
            through the plan's positions, with its own velocities and controls. Use it for
            a plan whose velocities are not the rate of its positions (a network short of
            convergence): the tracker then follows the positions the verdict checked,
            where the plan's own velocities would pull it off them.

    Raises:
        ValueError: If the plan does not match `env`, on a non-positive weight or an
            unknown `reference`.
    """

    def __init__(self, plan: Plan, env: Any = None, *, dt: float | None = None,
                 n_substeps: int = 1, q_position: float = 100.0, q_velocity: float = 10.0,
                 r: float = 1.0, terminal_scale: float = 10.0, sampling: str = "midpoint",
                 reference: str = "plan"):
        self.reference = check_choice("reference", reference, REFERENCES)
        self.source_plan, self.sampling = plan, sampling
        self.plan = spline_plan(plan) if reference == "spline" else plan
        self.weights = {key: check_float(key, value, minimum=0, exclusive=strict)
                        for key, value, strict in (("q_position", q_position, True),
                                                   ("q_velocity", q_velocity, False),
                                                   ("r", r, True),
                                                   ("terminal_scale", terminal_scale, False))}
        self._configure(plan.scenario, env, dt, n_substeps, plan.margin)
        self.tracker = make_tracker(self.plan, self.scenario, self.dt, 0, self.n_steps,
                                    self.n_substeps, sampling, self.weights)

    @property
    def gains(self) -> np.ndarray:
        """LQR gains, shape (n_steps, n_agents, dim, 2 dim)."""
        return self.tracker.gains

    def bind(self, env: Any) -> PlanTrackingPolicy:
        spec = env_spec(env)
        check_plan_matches(self.plan.scenario, spec.scenario, margin=self.plan.margin)
        if (not np.isclose(spec.dt, self.dt) or spec.n_steps != self.n_steps
                or spec.n_substeps != self.n_substeps):
            self.__init__(self.source_plan, env, sampling=self.sampling,
                          reference=self.reference, **self.weights)
        return self

    def act(self, positions: np.ndarray, velocities: np.ndarray, t: float) -> np.ndarray:
        return self.tracker.control(positions, velocities, self._step_index(t))
