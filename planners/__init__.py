"""planners: TSympOCNet (JAX + optax), the PINN baseline, validators and policies."""

from planners.evaluation.rollout import evaluate_policy
from planners.pipeline import PlanResult, TSympOCNetPlanner, plan_metrics, plan_scenario
from planners.plan import Plan, PlanMeta, load_plan, save_plan
from planners.policies.replanning import ReplanningPolicy
from planners.policies.replay import PlanReplayPolicy
from planners.policies.tracking import PlanTrackingPolicy
from planners.problem import ControlProblem, log_barrier_penalty
from planners.registry import PLANNERS, make_planner
from planners.tsympocnet.config import TSympOCNetConfig, load_config
from planners.tsympocnet.presets import PRESETS

__all__ = ["PLANNERS", "PRESETS", "ControlProblem", "Plan", "PlanMeta", "PlanReplayPolicy",
           "PlanResult", "PlanTrackingPolicy", "ReplanningPolicy", "TSympOCNetConfig",
           "TSympOCNetPlanner", "evaluate_policy", "load_config", "load_plan",
           "log_barrier_penalty", "make_planner", "plan_metrics", "plan_scenario", "save_plan"]
