"""The multi-seed room-swap runs of ``benchmarks/reproduce_paper.py --parts room``.

The planner itself is replaced by a stand-in that returns recorded metrics (these tests
check the benchmark's bookkeeping, not training): seeds are the outer loop, every run is
saved as it finishes, and a save keeps what another process wrote to the results file
meanwhile (the circle parts are run by separate processes on the same file).
"""

from __future__ import annotations

import json
from types import SimpleNamespace
from typing import Any

import pytest
from scripts import load_script

from planners.plan import PlanMeta

rp = load_script("benchmarks/reproduce_paper.py")


def _fake_plan(cost: float) -> Any:
    metrics = {"cost": cost, "cost_true": cost * 1.02, "cost_costate": cost,
               "min_pair_clearance": 1e-3, "min_obstacle_clearance": None,
               "min_wall_clearance": 0.02, "terminal_error": 0.0,
               "hamiltonian_residual": 1e-6, "runtime_s": 1.0, "iterations": 10}
    return SimpleNamespace(meta=PlanMeta(scenario={}, metrics=metrics))


@pytest.fixture
def room_run(monkeypatch: pytest.MonkeyPatch,
             tmp_path: Any) -> tuple[list[tuple[int, str, int]], dict[str, Any]]:
    """The runs made by a 2-seed room part and the results file it leaves."""
    out = tmp_path / "results.json"
    out.write_text(json.dumps({"single_obstacle": ["kept"], "commands": {"single": "c1"}}))
    seen: list[tuple[int, str, int]] = []

    def run_plan(scenario: Any, method: str, cfg: Any, seed: int,
                 margin: float = 0.0) -> tuple[Any, float]:
        assert margin == 0.0
        seen.append((scenario.n_agents, method, seed))
        if len(seen) == 2:  # another process writes its part while the room part runs
            data = json.loads(out.read_text())
            data["four_agents"] = {"of": 5}
            data["commands"]["four"] = "c2"
            out.write_text(json.dumps(data))
        on_disk = json.loads(out.read_text())
        if len(seen) > 1:  # the previous run is already saved
            assert len(on_disk["room_swap"]["runs"]) == len(seen) - 1
        return _fake_plan(0.07 + 0.001 * seed), 1.0

    monkeypatch.setattr(rp, "run_plan", run_plan)
    rp.main(["--parts", "room", "--seeds", "2", "--agents", "8,16", "--seed-start", "3",
             "--out", str(out)])
    return seen, json.loads(out.read_text())


def test_seeds_are_the_outer_loop(room_run: Any) -> None:
    runs, _ = room_run
    assert runs == [(8, "tsympocnet", 3), (8, "pinn", 3), (16, "tsympocnet", 3),
                    (16, "pinn", 3), (8, "tsympocnet", 4), (8, "pinn", 4),
                    (16, "tsympocnet", 4), (16, "pinn", 4)]


def test_saves_keep_what_other_processes_wrote(room_run: Any) -> None:
    _, data = room_run
    assert data["single_obstacle"] == ["kept"] and data["four_agents"] == {"of": 5}
    assert data["commands"]["single"] == "c1" and data["commands"]["four"] == "c2"
    room = data["commands"]["room"]
    assert room["seeds"] == [3, 4] and "--seeds 2" in room["command"]
    assert len(data["room_swap"]["runs"]) == 8
    assert all(r["load_after"].startswith("load average") for r in data["room_swap"]["runs"])
    cells = {(s["n_agents"], s["method"]): s["runs"] for s in data["room_swap"]["summary"]}
    assert cells == {(8, "tsympocnet"): 2, (8, "pinn"): 2, (16, "tsympocnet"): 2,
                     (16, "pinn"): 2}


def test_room_margin_goes_to_every_plan_under_its_own_key(monkeypatch: pytest.MonkeyPatch,
                                                           tmp_path: Any) -> None:
    out = tmp_path / "results.json"
    out.write_text(json.dumps({"room_swap": {"runs": ["kept"]}, "commands": {"room": "c0"}}))
    margins: list[float] = []

    def run_plan(scenario: Any, method: str, cfg: Any, seed: int,
                 margin: float = 0.0) -> tuple[Any, float]:
        margins.append(margin)
        return _fake_plan(0.07), 1.0

    monkeypatch.setattr(rp, "run_plan", run_plan)
    rp.main(["--parts", "room", "--seeds", "1", "--agents", "8", "--room-margin", "0.002",
             "--out", str(out)])
    data = json.loads(out.read_text())
    assert margins == [0.002, 0.002]  # TSympOCNet and PINN
    assert data["room_swap"] == {"runs": ["kept"]} and data["commands"]["room"] == "c0"
    rows = data["room_swap_margin_0.002"]["runs"]
    assert [r["margin"] for r in rows] == [0.002, 0.002]
    assert data["commands"]["room_margin_0.002"]["margin"] == 0.002


@pytest.mark.parametrize("value", ["-0.001", "nan", "inf"])
def test_room_margin_must_be_finite_and_non_negative(value: str, capsys: Any) -> None:
    with pytest.raises(SystemExit):
        rp.parse_args(["--parts", "room", "--room-margin", value])
    assert "--room-margin must be a finite number >= 0" in capsys.readouterr().err
