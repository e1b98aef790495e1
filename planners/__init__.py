"""planners: TSympOCNet (JAX + optax), the PINN baseline, validators and policies."""

from planners.plan import Plan, load_plan, save_plan
from planners.problem import ControlProblem, log_barrier_penalty
from planners.solve import PlanResult, TSympOCNetPlanner, plan_metrics, plan_scenario
from planners.tsympocnet.config import PRESETS, TSympOCNetConfig, load_config

__all__ = ["PRESETS", "ControlProblem", "Plan", "PlanResult", "TSympOCNetConfig",
           "TSympOCNetPlanner", "load_config", "load_plan", "log_barrier_penalty",
           "plan_metrics", "plan_scenario", "save_plan"]
