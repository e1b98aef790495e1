"""Validation of the PettingZoo env's action dict (one place for every bad-input branch)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from tsymp_env.scenario import Scenario

__all__ = ["actions_to_array"]


def actions_to_array(actions: Any, agents: list[str], live: np.ndarray,
                     scenario: Scenario) -> np.ndarray:
    """The live agents' actions as float32 (M, dim), clipped; zero rows for the others.

    Raises:
        TypeError: `actions` is not a mapping.
        KeyError: An unknown, departed or missing agent.
        ValueError: A wrong shape or a NaN/inf entry.
    """
    names = {f"drone_{i}": i for i in range(scenario.n_agents)}
    if not isinstance(actions, Mapping):
        raise TypeError(f"`actions` must be a dict {{agent: action}}, got "
                        f"{type(actions).__name__}")
    if len(actions) != len(agents) or any(a not in actions for a in agents):
        for a in actions:
            if a not in names:
                raise KeyError(f"unknown agent {a!r} in actions; agents are "
                               f"drone_0 .. drone_{scenario.n_agents - 1}")
            if a not in agents:
                raise KeyError(f"agent {a!r} has left the episode (terminated or "
                               f"truncated); give actions only for env.agents")
        missing = [a for a in agents if a not in actions]
        raise KeyError(f"missing action for live agent(s) {missing[:5]}"
                       f"{' ...' if len(missing) > 5 else ''}")
    d = scenario.dim
    try:
        live_u = np.array([actions[a] for a in agents], dtype=np.float64)
    except (TypeError, ValueError):
        live_u = None
    if live_u is None or live_u.shape != (len(agents), d):
        for a in agents:
            try:
                u = np.asarray(actions[a], dtype=np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(f"action of {a!r} must be a numeric array of shape ({d},), "
                                 f"got {actions[a]!r}") from err
            if u.shape != (d,):
                raise ValueError(f"action of {a!r} must have shape ({d},), got shape "
                                 f"{u.shape}: {actions[a]!r}")
        live_u = np.stack([np.asarray(actions[a], np.float64) for a in agents])
    if not np.all(np.isfinite(live_u)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(live_u), axis=-1))[0])
        raise ValueError(f"action of {agents[bad]!r} must be finite, got "
                         f"{np.asarray(actions[agents[bad]]).tolist()!r}")
    a_max = scenario.max_acceleration
    live_u = np.clip(live_u, -a_max, a_max).astype(np.float32)  # documented clipping
    if len(agents) == scenario.n_agents:
        return live_u
    full = np.zeros((scenario.n_agents, d), np.float32)
    full[live] = live_u
    return full
