"""The paper-reproduction benchmark's measurable tests (symmetry, summary, table, flags)."""

from __future__ import annotations

import numpy as np
import pytest
from scripts import load_script

rp = load_script("benchmarks/reproduce_paper.py")

CORNERS = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]])


def rotating_solution(twist: float) -> tuple[np.ndarray, np.ndarray]:
    """Four drones related by quarter turns: each goes to the opposite corner on an arc."""
    t = np.linspace(0.0, 1.0, 101)[:, None]
    angle = np.pi * t * twist
    base = CORNERS[0] * (1 - 2 * t)  # straight through the centre
    bend = np.stack([np.cos(angle[:, 0]), np.sin(angle[:, 0])], -1) * 0.2 * np.sin(np.pi * t)
    w0 = base + bend
    w = np.stack([w0 @ np.linalg.matrix_power(rp.QUARTER_TURN, i).T for i in range(4)], 1)
    return w, np.gradient(w, t[:, 0], axis=0)


def test_quarter_turn_maps_each_start_to_the_next() -> None:
    np.testing.assert_allclose(CORNERS @ rp.QUARTER_TURN.T, np.roll(CORNERS, -1, axis=0))


def test_symmetric_solution_is_detected() -> None:
    w, v = rotating_solution(1.0)
    out = rp.symmetry(w, v)
    assert out["symmetry_error"] < 1e-12 and out["symmetric_rotating"]


def test_one_pair_waiting_is_not_symmetric() -> None:
    w, v = rotating_solution(1.0)
    w = w.copy()
    w[:, 1::2] = w[np.clip(np.arange(len(w)) - 20, 0, None)][:, 1::2]  # drones 2, 4 lag behind
    out = rp.symmetry(w, np.gradient(w, axis=0))
    assert out["symmetry_error"] > 0.05 and not out["symmetric_rotating"]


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
