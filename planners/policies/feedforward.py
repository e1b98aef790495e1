"""Controls discretised for the environment: the held controls that fly a plan.

Sampling a plan's continuous control once per environment step (:mod:`planners.policies.
reference`) is second order in dt, but the error accumulates open loop: a plan at zero
clearance, held at the environment's default step, drifts into the obstacle it grazes
(the single-obstacle plan at drag 1 collides in every undisturbed episode, margin or not;
``docs/policies.md``). :func:`tracked_controls` removes that drift before the episode: it
flies the plan once in an undisturbed copy of the environment with the LQR tracker of
:class:`~planners.policies.tracking.PlanTrackingPolicy` and returns the controls the
tracker commanded. The environment is deterministic, so holding exactly those controls
open loop reproduces that flight step for step: the plan as the environment's own
integrator follows it. Under disturbances they are still open loop (they do not react).
"""

from __future__ import annotations

import numpy as np

from planners.plan import Plan
from tsymp_env.scenario import Scenario

__all__ = ["tracked_controls"]


def tracked_controls(plan: Plan, scenario: Scenario, dt: float, n_substeps: int = 1
                     ) -> np.ndarray:
    """The held controls that make the undisturbed environment fly `plan`.

    Args:
        plan: The plan.
        scenario: The environment's scenario (the plan must match it).
        dt: The environment's step.
        n_substeps: The environment's RK4 substeps per step.

    Returns:
        Controls in physical units, clipped to the action bound, shape
        (n_steps, n_agents, dim); a drone that left the episode early holds zero.

    Raises:
        ValueError: If the plan does not match the scenario.
    """
    from planners.policies.tracking import PlanTrackingPolicy
    from tsymp_env.env import DroneSwarmEnv

    env = DroneSwarmEnv(scenario, dt=dt, n_substeps=n_substeps)
    try:
        tracker = PlanTrackingPolicy(plan, env)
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
