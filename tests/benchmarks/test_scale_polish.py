"""``benchmarks/scale.py --polish``: IPOPT warm-started from a row's plan, and its table."""

from __future__ import annotations

from scripts import load_script

from planners.registry import make_planner
from tsymp_env.builtins import make_scenario

scale = load_script("benchmarks/scale.py")


def test_polishing_a_local_optimum_stays_there_and_is_tabled() -> None:
    scenario = make_scenario("room_swap", n_agents=4)
    plan, _ = make_planner("ipopt", seed=0, time_limit=60.0).plan(scenario)
    polish = scale.polish_row(plan, scenario, 0, 60.0)
    assert polish["polish_status"] == "Solve_Succeeded"
    cost = plan.meta.metric("cost_true")
    assert abs(polish["polish_cost_true"] - cost) <= 1e-3 * cost
    assert polish["polish_min_pair_clearance"] >= -1e-6 and polish["polish_limit_s"] == 60.0
    row = {"scenario": "room_swap_4", "method": "tsympocnet", "preset": "fast", "seed": 0,
           "cost_true": 2.0 * polish["polish_cost_true"], **polish}
    plain = {"scenario": "room_swap_8", "method": "tsympocnet", "preset": "fast", "seed": 0,
             "cost_true": 0.07}
    table = scale.format_polish([row, plain]).splitlines()
    assert len(table) == 3  # the header, its rule and the polished row only
    assert table[2].startswith("| room_swap_4 | tsympocnet (fast) | 0 |")
    assert "| 0.500 |" in table[2] and "| Solve_Succeeded |" in table[2]
