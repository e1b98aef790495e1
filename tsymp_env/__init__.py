"""tsymp_env: a PettingZoo drone-swarm environment and the shared world model.

The scenario model, dynamics, geometry and metrics here are used unchanged by
the planners in :mod:`planners`.
"""

from tsymp_env.builtins import BUILTIN_SCENARIOS, make_scenario
from tsymp_env.geometry import Geometry
from tsymp_env.scenario import Box, Circle, Scenario, Segment, load_scenario, save_scenario

__all__ = [
    "BUILTIN_SCENARIOS",
    "Box",
    "Circle",
    "Geometry",
    "Scenario",
    "Segment",
    "load_scenario",
    "make_scenario",
    "save_scenario",
]
