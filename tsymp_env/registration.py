"""Registration of the environment with PettingZoo's and Gymnasium's registries."""

from __future__ import annotations

import gymnasium
import pettingzoo

__all__ = ["ENV_ID", "register_envs"]

#: Id of the PettingZoo parallel env and of the Gymnasium centralised view.
ENV_ID = "tsymp/DroneSwarm-v0"


def register_envs() -> None:
    """Registers `ENV_ID` in both registries (idempotent, no override warnings)."""
    if ENV_ID not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", ENV_ID, entry_point="tsymp_env.env:DroneSwarmEnv")
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(ENV_ID, entry_point="tsymp_env.gym_env:DroneSwarmGymEnv",
                           disable_env_checker=False)
