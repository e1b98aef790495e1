"""Controls discretised for the environment: the held controls that fly a plan.

Sampling a plan's continuous control once per environment step (:mod:`planners.policies.
reference`) is second order in dt, but the error accumulates open loop: a plan at zero
clearance, held at the environment's default step, drifts into the obstacle it grazes
(the single-obstacle plan at drag 1 collides in every undisturbed episode, margin or not;
``docs/policies.md``). :func:`tracked_controls` removes that drift before the episode: it
flies the plan once in an undisturbed copy of the environment with the LQR tracker of
:class:`~planners.policies.tracking.PlanTrackingPolicy` and returns the controls the
tracker commanded. The tracker follows the clamped cubic spline through the plan's
positions (``reference="spline"``, :func:`~planners.policies.reference.path_spline`): for
a plan whose velocities are the rate of its positions that is the plan itself; for one
whose velocities are not (a network short of convergence, ``kinematic_error``) it is the
path through the positions that were checked, where tracking both references at once
strays between them (room_swap M = 64, ``fast-large``: flight clearance -1.2 mm against
+0.68 mm on the spline, the plan's own +0.64 mm). The environment is deterministic, so
holding exactly those controls open loop reproduces that flight step for step: the plan
as the environment's own integrator follows it. Under disturbances they are still open
loop (they do not react).
"""

from __future__ import annotations

import numpy as np

from planners.plan import Plan
from tsymp_env.scenario import Scenario

__all__ = ["tracked_controls"]


def tracked_controls(plan: Plan, scenario: Scenario, dt: float, n_substeps: int = 1,
                     reference: str = "spline") -> np.ndarray:
    """The held controls that make the undisturbed environment fly `plan`.

    Args:
        plan: The plan.
        scenario: The environment's scenario (the plan must match it).
        dt: The environment's step.
        n_substeps: The environment's RK4 substeps per step.
        reference: What the tracker follows: "spline" (default, the path through the
            plan's positions) or "plan" (its positions, velocities and controls as they
            are); see :class:`~planners.policies.tracking.PlanTrackingPolicy`.

    Returns:
        Controls in physical units, clipped to the action bound, shape
        (n_steps, n_agents, dim); a drone that left the episode early holds zero.

    Raises:
        ValueError: If the plan does not match the scenario, or on an unknown `reference`.
    """
    from planners.policies.tracking import PlanTrackingPolicy
    from tsymp_env.env import DroneSwarmEnv

    env = DroneSwarmEnv(scenario, dt=dt, n_substeps=n_substeps)
    try:
        tracker = PlanTrackingPolicy(plan, env, reference=reference)
        obs, _ = env.reset(seed=0)
        controls = []
        while env.agents:
            actions = tracker(obs)
            u = np.zeros_like(scenario.starts, dtype=np.float64)
            for agent, a in actions.items():
                u[env.agent_name_mapping[agent]] = a
            controls.append(u)
            obs, *_ = env.step(actions)
    finally:
        env.close()
    return np.asarray(controls)
