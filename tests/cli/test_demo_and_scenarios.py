"""`tsymp scenarios` lists the built-ins as documented; `tsymp demo` plans, writes, reports."""

from __future__ import annotations

import json

import numpy as np
import pytest
from needs import needs_extra

from planners.cli import main
from planners.plan import load_plan

# (M, dim, obstacles, walls) of each built-in, as its description states them.
DOCUMENTED = {
    "single_obstacle": ("1", "2", "1 circle", "yes"),
    "four_agents": ("4", "2", "1 circle", "yes"),
    "room_swap": ("8", "2", "none", "yes"),
    "maze": ("4", "2", "26 segment", "yes"),
    "swarm3d": ("100", "3", "2 box", "no"),
}


def test_scenarios_lists_every_builtin_with_its_size_and_obstacles(capsys):
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:5] == ["name", "M", "dim", "obstacles", "walls"]
    rows = {line.split()[0]: line for line in lines[1:]}
    assert set(rows) == set(DOCUMENTED)
    for name, (m, dim, obstacles, walls) in DOCUMENTED.items():
        fields = rows[name].split()
        assert fields[1:3] == [m, dim], rows[name]
        assert f" {obstacles} " in rows[name] and fields.count(walls) >= 1, rows[name]


@pytest.mark.usefixtures("jax_compile_cache")
def test_demo_plans_room_swap_and_writes_plan_metrics_and_gif(tmp_path, capsys):
    needs_extra("imageio", "render")
    out = tmp_path / "demo"
    assert main(["demo", "--agents", "4", "--steps-scale", "0.01", "--no-progress",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "demo: room_swap with 4 drones" in text
    plan = load_plan(out / "plan.npz")
    assert plan.positions.shape[1:] == (4, 2) and plan.meta.planner == "tsympocnet"
    # the room swap of 4: each drone ends where the opposite one started
    np.testing.assert_allclose(plan.positions[-1], -plan.positions[0], atol=1e-5)
    metrics = json.loads((out / "metrics.json").read_text())
    flat = json.dumps(metrics)
    assert "cost" in flat and "min_pair_clearance" in flat
    gif = (out / "plan.gif").read_bytes()
    assert gif[:6] in (b"GIF87a", b"GIF89a")
    assert str(out / "plan.gif") in text  # the paths it wrote are printed
