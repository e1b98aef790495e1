"""`tsymp plan` with the default auto pipeline: the exit code says whether the plan is verified."""

from __future__ import annotations

import json

import pytest

import planners.auto as auto
from planners.auto import EXIT_INFEASIBLE, EXIT_UNSOLVABLE
from planners.cli import main
from planners.guesses.closed_form import cubic_plan
from planners.pipeline import PlanResult
from planners.plan import load_plan
from planners.verdict import judge_plan
from tsymp_env.scenario import Circle, Scenario, Segment, save_scenario

ROOM = [[-0.6, 0.6], [-0.6, 0.6]]


@pytest.fixture
def straight_lines(monkeypatch):
    """The network attempts stand in as straight cubics (through any obstacle)."""
    def fake(scenario, *, config, seed, margin, n_times, progress, fly):
        verdict = judge_plan(cubic_plan(scenario, 401), scenario, fly=fly)
        return PlanResult(plan=verdict.plan, params=None, history=[], verdict=verdict)

    monkeypatch.setattr(auto, "plan_scenario", fake)
    monkeypatch.setenv("TSYMP_JAX_CACHE", "0")


def _file(tmp_path, obstacles, starts, goals, name="warehouse"):
    scenario = Scenario(name=name, dim=2, horizon=10.0, drag=0.0, radius=0.03, room=ROOM,
                        starts=starts, goals=goals, obstacles=obstacles)
    path = tmp_path / f"{name}.json"
    save_scenario(scenario, path)
    return str(path)


def test_a_proven_infeasible_file_exits_4_naming_drone_and_obstacle(tmp_path, capsys,
                                                                      straight_lines):
    walls = [Segment(start=a, end=b, half_width=0.01)
             for a, b in (([0.2, 0.2], [0.4, 0.2]), ([0.4, 0.2], [0.4, 0.4]),
                          ([0.4, 0.4], [0.2, 0.4]), ([0.2, 0.4], [0.2, 0.2]))]
    path = _file(tmp_path, walls, [[-0.4, -0.4]], [[0.3, 0.3]])
    out = tmp_path / "run"
    assert main(["plan", "--scenario", path, "--out", str(out)]) == EXIT_UNSOLVABLE
    printed = capsys.readouterr().out
    assert "proven before training" in printed and "drone 0 cannot reach its goal" in printed
    assert "(segment)" in printed
    assert not (out / "plan.npz").exists()


def test_no_verified_plan_exits_3_and_writes_the_best_marked_infeasible(tmp_path, capsys,
                                                                        straight_lines):
    path = _file(tmp_path, [Circle(center=[0.0, 0.02], radius=0.1)], [[-0.5, 0.0]],
                 [[0.5, 0.0]])
    out = tmp_path / "run"
    code = main(["plan", "--scenario", path, "--out", str(out), "--time-limit", "0.001"])
    assert code == EXIT_INFEASIBLE
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["feasible"] is False
    assert load_plan(out / "plan.npz").meta.metrics["feasible"] is False
    assert metrics["attempts"][0]["rung"] == "chosen preset"
    assert all(a["verdict"].startswith("skipped") for a in metrics["attempts"][1:])
    printed = capsys.readouterr().out
    assert "drone 0 is" in printed and "inside circle 0" in printed
    assert f"exit {EXIT_INFEASIBLE}" in printed


def test_a_verified_plan_exits_0_with_its_verdict(tmp_path, capsys, straight_lines):
    path = _file(tmp_path, [], [[-0.5, 0.2], [-0.5, -0.2]], [[0.5, 0.2], [0.5, -0.2]])
    out = tmp_path / "run"
    assert main(["plan", "--scenario", path, "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["feasible"] is True and metrics["flight"]["collision_steps"] == 0
    assert len(metrics["attempts"]) == 1
    assert "verdict                  feasible" in capsys.readouterr().out
