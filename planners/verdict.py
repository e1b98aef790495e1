"""The verdict on a plan, attached to it: verified, flown, and said in its metrics.

:func:`judge_plan` is the one place that decides whether a plan is feasible. It runs

- :func:`planners.validation.verify.verify_plan`: clearances against the scenario's true
  radius on the full time grid, refined where a crossing could hide between samples,
  the boundary conditions, the plan's own controls re-integrated open loop, the
  control bound;
- :func:`fly_plan`: the plan replayed in :class:`tsymp_env.env.DroneSwarmEnv` at its
  default step with no disturbance, holding the controls discretised for the
  environment (:func:`planners.policies.feedforward.tracked_controls`, along the spline
  through the plan's positions): no collision,
  every drone within the evaluation's goal tolerance at T.

A network's u = B^T p need not reproduce its own positions to the centimetre open loop
(the Hamiltonian residual integrates into a drift); the controls that fly are the
discretised ones, so with a flight the open-loop check of the plan's own controls is
reported but does not decide. The verdict goes into the plan's metrics:
``feasible`` (bool), ``verification`` (every failure as a sentence and the worst value
of each constraint) and ``flight``. :func:`planners.pipeline.plan_scenario`, the ``auto``
pipeline and ``tsymp plan`` all attach it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from planners.plan import Plan
from planners.validation.verify import ConstraintCheck, VerificationReport, verify_plan
from tsymp_env.scenario import Scenario

__all__ = ["GOAL_TOLERANCE", "Verdict", "fly_plan", "judge_plan"]

#: Success radius (m) of the flight, as :class:`planners.evaluation.EvaluationConfig`'s.
GOAL_TOLERANCE = 0.02


def fly_plan(plan: Plan, scenario: Scenario | None = None,
             goal_tolerance: float = GOAL_TOLERANCE) -> dict[str, Any]:
    """Replays `plan` open loop in the environment at its default step, no disturbance.

    Returns:
        ``success`` (no collision and every drone within `goal_tolerance` of its goal at
        T), ``collision_steps``, ``terminal_error`` and ``min_clearance`` of the flight.
    """
    from planners.evaluation.rollout import EvaluationConfig, evaluate_policy
    from planners.policies.replay import PlanReplayPolicy

    scenario = plan.scenario if scenario is None else scenario
    report = evaluate_policy(PlanReplayPolicy(plan), scenario,
                             EvaluationConfig(episodes=1, goal_tolerance=goal_tolerance))
    episode = report["episodes"][0]
    return {"success": bool(episode["success"]),
            "collision_steps": int(episode["collision_steps"]),
            "terminal_error": float(episode["terminal_error"]),
            "min_clearance": episode.get("min_clearance")}


class Verdict(NamedTuple):
    """Whether a plan is feasible, and why not.

    Attributes:
        plan: The plan with the verdict in its metrics.
        report: The verification.
        flight: The flight check (None when not flown).
    """

    plan: Plan
    report: VerificationReport
    flight: dict[str, Any] | None

    @property
    def failures(self) -> tuple[ConstraintCheck, ...]:
        """The failed checks that decide (with a flight, all but the open-loop drift)."""
        return tuple(c for c in self.report.failures
                     if not (c.kind == "open_loop" and self.flight is not None))

    @property
    def feasible(self) -> bool:
        return not self.failures and (self.flight is None or bool(self.flight["success"]))

    def score(self) -> float:
        """Larger is better: the most negative signed failure, 0 when feasible."""
        worst = 0.0
        for check in self.failures:
            worst = min(worst, check.slack)
        if self.flight is not None and not self.flight["success"]:
            worst = min(worst, -float(self.flight["terminal_error"]),
                        -1e-3 * self.flight["collision_steps"])
        return worst

    def message(self, limit: int = 3) -> str:
        """"feasible", or "infeasible: " and what fails, where and by how much."""
        parts = [c.message() for c in self.failures[:limit]]
        if len(self.failures) > limit:
            parts.append(f"... and {len(self.failures) - limit} more")
        flight = self.flight
        if flight is not None and not flight["success"]:
            parts.append(f"replayed in the environment: {flight['collision_steps']} "
                         f"collision step(s), terminal error {flight['terminal_error']:.3g}")
        return ("infeasible: " + "; ".join(parts)) if parts else "feasible"


def judge_plan(plan: Plan, scenario: Scenario | None = None, *, fly: bool = True) -> Verdict:
    """Verifies (and flies) `plan` and writes the verdict into its metrics.

    Args:
        plan: The plan.
        scenario: The true scenario (default the plan's own; its radius, not the plan's
            margin, is what is checked).
        fly: Also replay the plan in the environment.

    Returns:
        The verdict; ``verdict.plan`` carries ``feasible``, ``verification`` and
        ``flight`` in ``meta.metrics``.
    """
    scenario = plan.scenario if scenario is None else scenario
    report = verify_plan(plan, scenario)
    flight = fly_plan(plan, scenario) if fly else None
    verdict = Verdict(plan, report, flight)
    metrics = {**plan.meta.metrics, "feasible": verdict.feasible,
               "verification": {**report.to_dict(), "verdict": verdict.message(limit=10)},
               "flight": flight}
    return verdict._replace(plan=plan._replace(meta=plan.meta.replace(metrics=metrics)))
