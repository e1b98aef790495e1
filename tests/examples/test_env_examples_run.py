"""The environment's examples run (quick mode) and the rollout command works."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from planners.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_quickstart_example_runs():
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "rollout.py"), "--quick"],
                         capture_output=True, text=True, timeout=120, check=True,
                         env=os.environ | {"SDL_VIDEODRIVER": "dummy"})
    assert "t = 1.00: return" in out.stdout


def test_rollout_command_prints_metrics_and_writes_gif(tmp_path, capsys):
    gif = tmp_path / "r.gif"
    assert main(["rollout", "--scenario", "room_swap", "--agents", "4", "--steps", "20",
                 "--policy", "zero", "--gif", str(gif)]) == 0
    out = capsys.readouterr().out
    assert "scenario room_swap_4: M = 4" in out and "steps = 20" in out
    for key in ("cost ", "cost_true", "min_pair_clearance", "terminal_error", "total_reward"):
        assert key in out
    assert gif.stat().st_size > 0


def test_rollout_command_rejects_bad_input(capsys):
    assert main(["rollout", "--scenario", "nowhere.json"]) == 2
    assert "scenario must be a built-in name" in capsys.readouterr().err
    assert main(["rollout", "--scenario", "maze", "--steps", "1"]) == 2
    assert "`--steps` must be >= 2" in capsys.readouterr().err
