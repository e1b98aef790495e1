"""Planners for re-planning policies, built from the plan they start from.

:func:`make_replanner` returns ``(planner, warm_start)`` for
:class:`planners.policies.ReplanningPolicy`:

- ``"tsympocnet"``: :class:`planners.policies.network_replanner.TSympOCNetReplanner`,
  the plan's own network config cut to one stage of `steps` Adam steps (no L-BFGS, no
  warm-up) at the plan's final l and `eps_scale` times its final eps: one compiled program
  for every re-plan (:mod:`planners.policies.replan_program`). It warm-starts from
  network parameters: pass `params` (``PlanResult.params`` of
  :func:`planners.pipeline.plan_scenario`, or :func:`planners.plan.load_plan_params` of a
  ``plan.npz`` saved with them); without them the first re-plan starts from the
  untrained network.
- ``"ipopt"``: :class:`planners.baselines.collocation.CollocationPlanner` (direct multiple
  shooting, CasADi + IPOPT, extra ``ipopt``), warm-started from the plan itself and then
  from each previous solution. About a second per re-plan of 8 drones on this machine.

Both re-plan with the margin `margin` (default: the larger of the plan's and
:data:`REPLAN_MARGIN`). IPOPT's is made by :func:`planners.registry.make_planner`;
:data:`REPLANNERS` lists the registry's methods that can re-plan.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Any

from planners.plan import Plan
from planners.registry import PLANNERS, make_planner
from tsymp_env.checks import check_choice, check_float, check_int

__all__ = ["REPLANNERS", "REPLAN_EPS_SCALE", "REPLAN_LATENCY_BUDGET", "REPLAN_LEARNING_RATE",
           "REPLAN_MARGIN", "REPLAN_STEPS", "REPLAN_TIMES", "make_replanner",
           "parse_latency_budget"]

#: TSympOCNet re-plans (docs/policies.md): Adam steps, learning rate, time samples per
#: step, and the penalty weight as a multiple of the plan's final one (a pop-up obstacle
#: must push the paths aside within the small budget).
REPLAN_STEPS = 100
REPLAN_LEARNING_RATE = 1e-2
REPLAN_TIMES = 100
REPLAN_EPS_SCALE = 10.0
#: The least margin of the re-plans' constraints (the plan's when larger): a re-plan flies
#: off its checked path by noise and by the few steps before it takes over (on room_swap
#: M = 8 with a pop-up obstacle: 17 of 20 episodes clear with the plan's 5 mm, 20 of 20
#: with 1 cm; docs/policies.md).
REPLAN_MARGIN = 0.01
#: Seconds of a TSympOCNet re-plan's Adam steps: each re-plan runs as many of its steps as
#: fit (measured on room_swap: all 100 at M = 8, 41 to 54 at M = 16, where 100 steps took
#: 0.6 to 1.3 s and lost most obstacle and failure episodes; docs/policies.md).
REPLAN_LATENCY_BUDGET = 0.35


def parse_latency_budget(text: str) -> float | None:
    """A command line's latency budget: "none", or seconds > 0.

    Raises:
        argparse.ArgumentTypeError: Otherwise (the message names the value).
    """
    if text.strip().lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be 'none' or seconds > 0, got {text!r}")
    return value


def _ipopt(plan: Plan, *, n_intervals: int, time_limit: float | None, margin: float,
           **_: Any) -> tuple[Any, Any]:
    n_intervals = check_int("n_intervals", n_intervals, minimum=2)
    planner = make_planner("ipopt", n_intervals=n_intervals, margin=margin,
                           time_limit=time_limit)
    return planner, plan


def _tsympocnet(plan: Plan, *, steps: int, params: Any, seed: int, learning_rate: float,
                eps_scale: float, n_times: int, margin: float, latency_budget: float | None,
                **_: Any) -> tuple[Any, Any]:
    from planners.policies.network_replanner import TSympOCNetReplanner
    from planners.tsympocnet.config import TSympOCNetConfig
    from planners.tsympocnet.presets import default_preset, preset

    steps = check_int("steps", steps, minimum=1)
    eps_scale = check_float("eps_scale", eps_scale, minimum=0, exclusive=True)
    meta = plan.meta
    base = (TSympOCNetConfig.from_dict(meta.config, source="plan meta config")
            if meta.planner == "tsympocnet" and meta.config else
            preset(default_preset(plan.scenario)))
    final_eps, final_l = base.schedule()[-1]
    eps = float(final_eps if meta.eps is None else meta.eps)
    l = float(final_l if meta.l is None else meta.l)
    config = base.replace(stages=1, adam_steps=steps, lbfgs_steps=0, warmup=False,
                          stop_when_clear=False, repair_stages=0,
                          eps0=eps * eps_scale, l0=l, chunk=min(base.chunk, steps),
                          learning_rate=learning_rate, lr_decay=1.0, n_times=n_times)
    # One compiled program for every re-plan; no verification or flight per re-plan
    # (the re-planning policy checks the planned clearance and tracks each plan itself).
    return TSympOCNetReplanner(plan.scenario, config, margin=margin, seed=seed,
                               latency_budget=latency_budget), params


# How each registered method re-plans from a plan (the registry's names only).
_SETUPS: dict[str, Callable[..., tuple[Any, Any]]] = {"tsympocnet": _tsympocnet,
                                                      "ipopt": _ipopt}
REPLANNERS = tuple(name for name in PLANNERS if name in _SETUPS)


def make_replanner(kind: str, plan: Plan, *, steps: int = REPLAN_STEPS, n_intervals: int = 50,
                   time_limit: float | None = 30.0, params: Any = None, seed: int = 0,
                   learning_rate: float = REPLAN_LEARNING_RATE, n_times: int = REPLAN_TIMES,
                   eps_scale: float = REPLAN_EPS_SCALE, margin: float | None = None,
                   latency_budget: float | None = REPLAN_LATENCY_BUDGET) -> tuple[Any, Any]:
    """The planner and first warm start of a re-planning policy that starts from `plan`.

    Args:
        kind: One of :data:`REPLANNERS` ("tsympocnet" or "ipopt").
        plan: The first plan (its margin, config and final penalty are reused).
        steps: TSympOCNet: Adam steps per re-plan (the small budget; with
            `latency_budget`, the most).
        n_intervals: IPOPT: shooting intervals over the remaining horizon.
        time_limit: IPOPT: wall-clock limit per re-plan in seconds.
        params: TSympOCNet: network parameters of `plan` (the warm start; see
            :func:`planners.plan.load_plan_params`).
        seed: TSympOCNet: PRNG seed.
        learning_rate: TSympOCNet: Adam's rate per re-plan.
        n_times: TSympOCNet: time samples per Adam step.
        eps_scale: TSympOCNet: the re-plans' penalty weight over the plan's final one.
        margin: Radius inflation of the re-plans' constraints (None: the larger of the
            plan's margin and :data:`REPLAN_MARGIN`).
        latency_budget: TSympOCNet: seconds (default :data:`REPLAN_LATENCY_BUDGET`): each
            re-plan runs as many of the `steps` as fit in that wall-clock time on this
            machine (at least 10; see
            :class:`planners.policies.network_replanner.TSympOCNetReplanner`); None: all
            `steps`, whatever they take (reproducible on any machine).

    Raises:
        ValueError: On an unknown `kind` or a bad budget.
    """
    check_choice("kind", kind, REPLANNERS)
    margin = (max(plan.margin, REPLAN_MARGIN) if margin is None
              else check_float("margin", margin, minimum=0))
    return _SETUPS[kind](plan, steps=steps, n_intervals=n_intervals, time_limit=time_limit,
                         params=params, seed=seed, learning_rate=learning_rate,
                         n_times=n_times, eps_scale=eps_scale, margin=margin,
                         latency_budget=latency_budget)
