"""The drone-swarm environment as an RLlib ``MultiAgentEnv`` (extra ``rllib``).

:class:`SwarmMultiAgentEnv` is a thin shell over ``DroneSwarmEnv`` (the same pure step,
observations and rewards) with the two conventions of the SB3 views of
:mod:`planners.rl.envs`, so that both backends train on one problem:

- actions are each drone's acceleration over ``max_acceleration``, in [-1, 1] (clipped);
- the end of the episode at ``max_steps`` is reported as *termination*, not truncation:
  the terminal penalty is paid there and the observation holds the time remaining, so
  there is no value to bootstrap past it.

RLlib's own wrapper, ``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``,
also runs on ``DroneSwarmEnv`` unchanged (:func:`make_pettingzoo_env`); it keeps the
physical action units and reports the horizon as truncation. ``benchmarks/rl_throughput.py``
measures both.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from tsymp_env.env import DroneSwarmEnv
from tsymp_env.options import EnvOptions, resolve_options
from tsymp_env.scenario import Scenario

__all__ = ["SwarmMultiAgentEnv", "env_creator", "make_pettingzoo_env"]


class SwarmMultiAgentEnv(MultiAgentEnv):
    """Every drone of one ``DroneSwarmEnv`` as an agent of an RLlib ``MultiAgentEnv``.

    Observation of an agent: its ``DroneSwarmEnv`` observation (same space). Action: its
    acceleration over ``max_acceleration``, ``Box(-1, 1, (dim,))``, clipped. Reward: its
    ``DroneSwarmEnv`` reward. Every drone stays in the episode until ``max_steps``
    (``on_collision="continue"``); there every drone is terminated, ``__all__`` is True
    and each info adds ``final_goal_distance`` and ``collision_steps`` (the drone's steps
    with negative clearance in the episode).

    Args:
        scenario: The scenario (or a built-in name or JSON path).
        options: The environment's settings; ``on_collision`` must be "continue".
        **env_kwargs: Fields of :class:`~tsymp_env.options.EnvOptions`, overriding `options`.

    Raises:
        ValueError: On ``on_collision="terminate"`` or a render mode.
    """

    def __init__(self, scenario: Scenario | str, *, options: EnvOptions | None = None,
                 **env_kwargs: Any) -> None:
        super().__init__()
        options = resolve_options(options, **env_kwargs)
        if options.terminate_on_collision:
            raise ValueError(f"SwarmMultiAgentEnv needs on_collision='continue', got "
                             f"{options.on_collision!r}")
        if options.render_mode is not None:
            raise ValueError(f"SwarmMultiAgentEnv does not render, got render_mode "
                             f"{options.render_mode!r}; evaluate with planners.evaluation")
        self.env = DroneSwarmEnv(scenario, options=options)
        self.scenario = self.env.scenario
        self.possible_agents = list(self.env.possible_agents)
        self.agents = list(self.possible_agents)
        space = self.env.observation_space(self.possible_agents[0])
        act = gymnasium.spaces.Box(-1.0, 1.0, (self.scenario.dim,), dtype=np.float32)
        self.observation_spaces = {a: space for a in self.possible_agents}
        self.action_spaces = {a: act for a in self.possible_agents}
        self._collisions = np.zeros(len(self.possible_agents), np.int64)

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        obs, _ = self.env.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._collisions[:] = 0
        return obs, {a: {} for a in obs}

    def step(self, action_dict: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        a_max = self.scenario.max_acceleration
        missing = [a for a in self.possible_agents if a not in action_dict]
        if missing:
            raise KeyError(f"SwarmMultiAgentEnv needs an action for every drone, missing "
                           f"{missing[:5]}")
        actions = {a: np.clip(np.asarray(action_dict[a], np.float32), -1.0, 1.0) * a_max
                   for a in self.possible_agents}
        obs, rewards, _, truncations, infos = self.env.step(actions)
        self._collisions += np.array([infos[a]["collided"] for a in self.possible_agents])
        done = all(truncations.values())
        if done:
            for i, a in enumerate(self.possible_agents):
                infos[a] = {"final_goal_distance": float(infos[a]["goal_distance"]),
                            "collision_steps": int(self._collisions[i])}
            self.agents = []
        else:
            infos = {a: {} for a in infos}
        terminateds = {a: done for a in obs}
        terminateds["__all__"] = done
        truncateds = {a: False for a in obs}
        truncateds["__all__"] = False
        return obs, rewards, terminateds, truncateds, infos


def env_creator(env_config: dict[str, Any]) -> SwarmMultiAgentEnv:
    """RLlib's env factory: ``env_config`` holds ``scenario`` (a scenario dict) and the
    ``DroneSwarmEnv`` keyword arguments under ``env_kwargs``."""
    scenario = Scenario.from_dict(env_config["scenario"])
    return SwarmMultiAgentEnv(scenario, **env_config.get("env_kwargs", {}))


def make_pettingzoo_env(env_config: dict[str, Any]) -> Any:
    """RLlib's own ``ParallelPettingZooEnv`` around ``DroneSwarmEnv`` (same config as
    :func:`env_creator`): physical action units, the horizon as truncation."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    scenario = Scenario.from_dict(env_config["scenario"])
    return ParallelPettingZooEnv(DroneSwarmEnv(scenario, **env_config.get("env_kwargs", {})))
