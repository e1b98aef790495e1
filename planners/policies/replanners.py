"""Planners for re-planning policies, built from the plan they start from.

:func:`make_replanner` returns ``(planner, warm_start)`` for
:class:`planners.policies.ReplanningPolicy`:

- ``"tsympocnet"``: :class:`planners.pipeline.TSympOCNetPlanner` with the plan's own
  network config cut to one stage of `steps` Adam steps (no L-BFGS, no warm-up) at
  the plan's final (eps, l), and the plan's margin. It warm-starts from network
  parameters: pass `params` (``PlanResult.params`` of :func:`planners.pipeline.plan_scenario`);
  ``plan.npz`` does not hold them, so without `params` the first re-plan starts
  from the untrained network.
- ``"ipopt"``: :class:`planners.baselines.collocation.CollocationPlanner` (direct multiple
  shooting, CasADi + IPOPT, extra ``ipopt``) with the plan's margin, warm-started
  from the plan itself and then from each previous solution. About a second per
  re-plan of 8 drones on this machine.
"""

from __future__ import annotations

from typing import Any

from planners.plan import Plan

__all__ = ["REPLANNERS", "make_replanner"]

REPLANNERS = ("tsympocnet", "ipopt")


def make_replanner(kind: str, plan: Plan, *, steps: int = 300, n_intervals: int = 50,
                   time_limit: float | None = 30.0, params: Any = None,
                   seed: int = 0) -> tuple[Any, Any]:
    """The planner and first warm start of a re-planning policy that starts from `plan`.

    Args:
        kind: "tsympocnet" or "ipopt".
        plan: The first plan (its margin, config and final penalty are reused).
        steps: TSympOCNet: Adam steps per re-plan (the small budget).
        n_intervals: IPOPT: shooting intervals over the remaining horizon.
        time_limit: IPOPT: wall-clock limit per re-plan in seconds.
        params: TSympOCNet: network parameters of `plan` (the warm start).
        seed: TSympOCNet: PRNG seed.

    Raises:
        ValueError: On an unknown `kind` or a bad budget.
    """
    if kind not in REPLANNERS:
        raise ValueError(f"`kind` must be one of {list(REPLANNERS)}, got {kind!r}")
    if kind == "ipopt":
        from planners.baselines.collocation.planner import CollocationPlanner

        if not (isinstance(n_intervals, int) and n_intervals >= 2):
            raise ValueError(f"`n_intervals` must be an int >= 2, got {n_intervals!r}")
        return CollocationPlanner(n_intervals=n_intervals, margin=plan.margin,
                                  time_limit=time_limit), plan
    from planners.pipeline import TSympOCNetPlanner
    from planners.tsympocnet.config import TSympOCNetConfig
    from planners.tsympocnet.presets import default_preset, preset

    if not (isinstance(steps, int) and steps >= 1):
        raise ValueError(f"`steps` must be an int >= 1, got {steps!r}")
    meta = plan.meta
    base = (TSympOCNetConfig.from_dict(meta["config"], source="plan meta config")
            if meta.get("planner") == "tsympocnet" and isinstance(meta.get("config"), dict)
            and meta["config"] else
            preset(default_preset(plan.scenario.name, plan.scenario.n_agents)))
    eps, l = (float(meta.get("eps", base.schedule()[-1][0])),
              float(meta.get("l", base.schedule()[-1][1])))
    config = base.replace(stages=1, adam_steps=steps, lbfgs_steps=0, warmup=False, eps0=eps,
                          l0=l, chunk=min(base.chunk, steps))
    return TSympOCNetPlanner(config, seed=seed, margin=plan.margin), params
