"""The paper-reproduction benchmark's own tests (summary, table, flags, saved rows)."""

from __future__ import annotations

import json

import pytest
from scripts import load_script

rp = load_script("benchmarks/reproduce_paper.py")

def test_summary_statistics_and_targets() -> None:
    rows = [{"n_agents": 8, "method": "tsympocnet", "cost": c, "cost_true": c * 1.02,
             "min_pair_clearance": d,
             "runtime_s": 10.0, "terminal_error": 0.0} for c, d in ((0.072, 0.01), (0.074, 0.0))]
    rows += [{"n_agents": 8, "method": "pinn", "cost": 0.09, "cost_true": 0.01,
              "min_pair_clearance": -1e-3,
              "runtime_s": 5.0, "terminal_error": 0.3}]
    summary = {s["method"]: s for s in rp.summarise_room(rows)}
    ts = summary["tsympocnet"]
    assert ts["runs"] == 2 and ts["cost"] == pytest.approx((0.073, 0.001))
    assert ts["all_D_nonnegative"] and not summary["pinn"]["all_D_nonnegative"]
    assert ts["within_2pct_of_published_or_lower"] and ts["ahead_of_pinn_on_cost"]
    assert summary["pinn"]["max_terminal_error"] == 0.3
    assert ts["runs_below_lower_bound"] == 0 and summary["pinn"]["runs_below_lower_bound"] == 1
    table = rp.format_table(rp.summarise_room(rows))
    assert "| 8 | tsympocnet | 2 |" in table and "0.0720 +/- 0.0003" in table


def test_flags_are_validated() -> None:
    args = rp.parse_args(["--quick", "--parts", "room"])
    assert args.seeds == 2 and args.four_seeds == 2 and args.parts == ["room"]
    assert rp.parse_args([]).seeds == 10
    with pytest.raises(SystemExit):
        rp.parse_args(["--parts", "maze"])
    with pytest.raises(SystemExit):
        rp.parse_args(["--scale", "0"])


def test_rows_merge_by_seed_and_commands_accumulate(tmp_path) -> None:
    out = str(tmp_path / "r.json")
    rows = [{"seed": s, "cost": 1.0, "command": "a"} for s in (0, 1, 2)]
    rp.merge_results(out, {"four_agents": {"runs": rows}, "room_swap": {"kept": 1}}, "four", rows)
    merged = rp.merge_rows(out, "four_agents", [{"seed": 1, "cost": 2.0, "command": "b"}], "seed")
    assert [(m["seed"], m["cost"]) for m in merged] == [(0, 1.0), (1, 2.0), (2, 1.0)]
    rp.merge_results(out, {"four_agents": {"runs": merged}}, "four", merged)
    with open(out, encoding="utf-8") as f:
        saved = json.load(f)
    assert saved["room_swap"] == {"kept": 1} and saved["commands"]["four"]["command"] == "a ; b"
