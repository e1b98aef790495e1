"""Planners and RL agents on one scenario, one evaluation, one table.

Every method is flown by :func:`planners.evaluation.rollout.evaluate_policy` with the same
:class:`~planners.evaluation.rollout.EvaluationConfig` (episodes, seeds, disturbances): a plan
as replay and LQR tracking policies, an RL run through ``predict`` on the Gymnasium view.
The table has, per method: success rate, collisions, control cost, terminal error, the
compute it took to obtain the policy (planning or training wall time) and the policy's
time per step.
"""

from __future__ import annotations

import json
import os
from typing import Any

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy
from tsymp_env.scenario import Scenario

__all__ = ["COLUMNS", "bar_chart", "compare_methods", "markdown_table", "write_comparison"]

#: (row key, table header) of the comparison table.
COLUMNS = (("method", "method"), ("success_rate", "success"),
           ("collision_steps", "collision steps / episode"), ("cost", "control cost"),
           ("terminal_error", "terminal error"), ("compute_s", "compute to obtain (s)"),
           ("ms_per_step", "policy ms / step"))


def _plan_policies(path: str, references: tuple[str, ...] = ("plan",)
                   ) -> list[tuple[str, Any, float, dict[str, Any]]]:
    from planners.plan import load_plan
    from planners.policies.replay import PlanReplayPolicy
    from planners.policies.tracking import PlanTrackingPolicy
    from planners.registry import PLANNERS

    file = os.path.join(path, "plan.npz") if os.path.isdir(path) else path
    if not os.path.exists(file):
        raise FileNotFoundError(f"--plan: no plan file at {file!r}; give plan.npz or a "
                                f"directory written by `tsymp plan`")
    plan = load_plan(file)
    planner = plan.meta.planner or "tsympocnet"
    spec = PLANNERS.get(planner)
    name = planner if spec is None else spec.label
    if plan.margin > 0:
        name += f" (margin {1e3 * plan.margin:g} mm)"
    compute = float(plan.meta.metric("runtime_s", float("nan")))
    source = {"plan": os.path.relpath(file), "seed": plan.meta.seed,
              "margin": plan.margin}
    out = [] if spec is not None and not spec.replayable else [
        (f"{name} replay", PlanReplayPolicy(plan), compute, source)]
    return [*out, *((f"{name} tracking" + ("" if ref == "plan" else f" ({ref})"),
                      PlanTrackingPolicy(plan, reference=ref), compute, source)
                     for ref in references)]


def _row(method: str, report: dict[str, Any], compute_s: float,
         source: dict[str, Any]) -> dict[str, Any]:
    a = report["aggregate"]
    return {"method": method, "success_rate": a["success_rate"],
            "collision_steps": a["collision_steps"]["mean"],
            "episodes_with_collision": a["episodes_with_collision"],
            "cost": a["cost_control"]["mean"], "terminal_error": a["terminal_error"]["mean"],
            "min_clearance": a["min_clearance"]["mean"] if "min_clearance" in a else None,
            "compute_s": compute_s, "ms_per_step": 1e3 * a["policy_seconds_per_step"]["mean"],
            "episodes": a["episodes"], **source}


def compare_methods(scenario: Scenario, *, plans: list[str] = (), models: list[str] = (),
                    config: EvaluationConfig | None = None,
                    references: tuple[str, ...] = ("plan",)) -> list[dict[str, Any]]:
    """Evaluates every plan (replay and tracking) and every SB3 run on `scenario`.

    Args:
        scenario: The environment's scenario (every plan and run must match it).
        plans: plan.npz files or directories written by ``tsymp plan``.
        models: Run directories written by ``tsymp train-rl`` (SB3 or RLlib).
        config: The evaluation (view is set per method); default 20 episodes.
        references: What each plan's tracking rows follow, one row per entry (see
            :class:`~planners.policies.tracking.PlanTrackingPolicy`): ``"plan"``, the
            plan's own states (the row "X tracking"), ``"spline"``, the spline through its
            positions ("X tracking (spline)").

    Returns:
        One row per method with the keys of :data:`COLUMNS` and the sources.

    Raises:
        ValueError: Without any method, when a plan or run does not match `scenario`, or
            on an unknown or empty `references`.
    """
    from dataclasses import replace

    from planners.policies.tracking import REFERENCES
    from planners.rl.policy import load_policy

    if not plans and not models:
        raise ValueError("nothing to compare: give at least one --plan DIR or --model DIR")
    references = tuple(references)
    if not references or any(r not in REFERENCES for r in references):
        raise ValueError(f"references must be a non-empty list of {list(REFERENCES)}, got "
                         f"{list(references)}")
    config = config or EvaluationConfig()
    rows = []
    for path in plans:
        for method, policy, compute, source in _plan_policies(path, references):
            report = evaluate_policy(policy, scenario, replace(config, view="parallel"))
            rows.append(_row(method, report, compute, source))
    for path in models:
        policy = load_policy(path)
        report = evaluate_policy(policy, scenario, replace(config, view="gym"))
        run = policy.run
        source = {"model": os.path.relpath(path), "seed": run["seed"],
                  "segment_seeds": [s["seed"] for s in run["segments"]],
                  "timesteps": run["total_timesteps"]}
        rows.append(_row(policy.label, report,
                         policy.training_seconds, source))
    return rows


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.0f}"
    return str(value)


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table with the columns of :data:`COLUMNS`."""
    lines = ["| " + " | ".join(h for _, h in COLUMNS) + " |",
             "|" + "|".join("---" for _ in COLUMNS) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row[k]) for k, _ in COLUMNS) + " |")
    return "\n".join(lines)


def bar_chart(rows: list[dict[str, Any]], path: str, title: str = "") -> str:
    """One bar panel per numeric column of :data:`COLUMNS` (log scale where positive)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = COLUMNS[1:]
    fig, axes = plt.subplots(1, len(cols), figsize=(3.0 * len(cols), 3.4))
    names = [r["method"] for r in rows]
    for ax, (key, header) in zip(axes, cols):
        values = [float(r[key]) for r in rows]
        ax.bar(range(len(rows)), values, color=[f"C{i}" for i in range(len(rows))])
        if key in ("cost", "terminal_error", "compute_s", "ms_per_step") and \
                all(v > 0 for v in values):
            ax.set_yscale("log")
        ax.set_title(header, fontsize=9)
        ax.set_xticks(range(len(rows)), names, rotation=60, ha="right", fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_comparison(rows: list[dict[str, Any]], out: str, title: str,
                     extra: dict[str, Any] | None = None) -> dict[str, str]:
    """Writes compare.md, compare.json and compare.png into `out`; returns the paths."""
    os.makedirs(out, exist_ok=True)
    paths = {k: os.path.join(out, f"compare.{k}") for k in ("md", "json", "png")}
    with open(paths["md"], "w", encoding="utf-8") as f:
        f.write(f"{title}\n\n{markdown_table(rows)}\n")
    with open(paths["json"], "w", encoding="utf-8") as f:
        json.dump({**(extra or {}), "rows": rows}, f, indent=1)
    bar_chart(rows, paths["png"], title)
    return paths
