"""A plan as a policy: open-loop replay, LQR tracking and re-planning.

Every policy here acts in :class:`tsymp_env.env.DroneSwarmEnv` like any other:

- ``policy(observations)``: the ParallelEnv's observation dict in, the action
  dict out (accelerations in physical units, float32, clipped to the action bound);
- ``policy.predict(observation, state=None, episode_start=None, deterministic=True)``:
  the stable-baselines3 signature on the Gymnasium view ``DroneSwarmGymEnv`` (flat
  joint observation in, joint action in [-1, 1] out), so one evaluation loop
  (:mod:`planners.evaluation`) runs plan policies and SB3 models alike.

What a policy reads: the observation, never ``env.state()``. Each drone's
observation starts with its own position, its own velocity, its goal minus its
position and the time remaining / T (``tsymp_env.env`` documents the layout), so the
observations of all drones carry the exact global state and the time. Reading them
keeps the policies honest (an RL policy sees the same thing), lets them run behind
SB3's ``predict`` with no handle on the environment, and makes replay and tracking
pure functions of the observation (the step index is recovered from the time).
The one thing a policy takes from the environment is its configuration
(scenario, dt, substeps), through the ``env`` argument or :meth:`bind`, and that is
where a plan made for another problem is refused.
"""

from planners.policies.base import Planner
from planners.policies.detour import RouteDetour
from planners.policies.observation import EnvSpec, env_spec, state_from_observation
from planners.policies.replanners import REPLANNERS, make_replanner
from planners.policies.replanning import ReplanningPolicy
from planners.policies.replay import PlanReplayPolicy
from planners.policies.tracking import PlanTrackingPolicy

__all__ = ["REPLANNERS", "EnvSpec", "PlanReplayPolicy", "PlanTrackingPolicy", "Planner",
           "ReplanningPolicy", "RouteDetour", "env_spec", "make_replanner",
           "state_from_observation"]
