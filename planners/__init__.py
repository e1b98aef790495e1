"""planners: TSympOCNet (JAX + optax), the PINN baseline, validators and policies."""

from planners.plan import Plan, load_plan, save_plan
from planners.problem import ControlProblem, log_barrier_penalty

__all__ = ["ControlProblem", "Plan", "load_plan", "log_barrier_penalty", "save_plan"]
