"""planners: TSympOCNet (JAX + optax), the PINN baseline, validators and policies."""

from planners.evaluate import evaluate_policy
from planners.plan import Plan, load_plan, save_plan
from planners.policy import PlanReplayPolicy, PlanTrackingPolicy, ReplanningPolicy
from planners.problem import ControlProblem, log_barrier_penalty
from planners.solve import PlanResult, TSympOCNetPlanner, plan_metrics, plan_scenario
from planners.tsympocnet.config import PRESETS, TSympOCNetConfig, load_config

__all__ = ["PRESETS", "ControlProblem", "Plan", "PlanReplayPolicy", "PlanResult",
           "PlanTrackingPolicy", "ReplanningPolicy", "TSympOCNetConfig", "TSympOCNetPlanner",
           "evaluate_policy", "load_config", "load_plan", "log_barrier_penalty", "plan_metrics",
           "plan_scenario", "save_plan"]
