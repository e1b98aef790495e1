"""tsymp_env: a PettingZoo drone-swarm environment and the shared world model.

The scenario model, dynamics, geometry and metrics here are used unchanged by
the planners in :mod:`planners`.

Importing the package registers the environment as ``"tsymp/DroneSwarm-v0"`` in
PettingZoo's parallel registry (``pettingzoo.make("parallel", "tsymp/DroneSwarm-v0",
scenario="maze")``) and its centralised view under the same id in Gymnasium's
registry (``gymnasium.make("tsymp/DroneSwarm-v0", scenario="maze")``).
"""

from tsymp_env.batch import BatchedDroneSwarm
from tsymp_env.builtins import BUILTIN_SCENARIOS, make_scenario
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.events import (
    AddObstacle,
    Disable,
    Event,
    SetGoal,
    World,
    event_from_dict,
    load_events,
)
from tsymp_env.geometry import Geometry
from tsymp_env.gym_env import DroneSwarmGymEnv
from tsymp_env.options import EnvOptions
from tsymp_env.registration import ENV_ID, register_envs
from tsymp_env.scenario import Box, Circle, Scenario, Segment, load_scenario, save_scenario

__all__ = [
    "BUILTIN_SCENARIOS",
    "AddObstacle",
    "BatchedDroneSwarm",
    "ENV_ID",
    "Box",
    "Circle",
    "Disable",
    "DroneSwarmEnv",
    "DroneSwarmGymEnv",
    "EnvOptions",
    "Event",
    "Geometry",
    "Scenario",
    "Segment",
    "SetGoal",
    "World",
    "event_from_dict",
    "load_events",
    "load_scenario",
    "make_scenario",
    "register_envs",
    "save_scenario",
]

register_envs()
