"""The bookkeeping of ``benchmarks/pair_profile.py``: fitted exponents, scale rows, the plot."""

from __future__ import annotations

import math
from typing import Any

import pytest
from scripts import load_script

pp = load_script("benchmarks/pair_profile.py")


def _rows(exponent: float, sizes: tuple[int, ...] = (8, 16, 32, 64, 128)) -> list[dict]:
    return [{"n_agents": m, "adam_all": 1e-3 * m ** exponent, "adam_nb": 2e-3 * m}
            for m in sizes]


def test_fit_exponent_recovers_a_power_law_from_the_start_size() -> None:
    rows = _rows(1.7)
    rows[0]["adam_all"] *= 50.0  # below the fit's start: must not move the slope
    assert pp.fit_exponent(rows, "adam_all", 16) == pytest.approx(1.7, abs=1e-9)
    assert pp.fit_exponent(rows, "adam_nb", 32) == pytest.approx(1.0, abs=1e-9)
    assert pp.fit_exponent(rows, "adam_all", 8) < 1.7 - 0.1  # the outlier flattens it
    assert pp.fit_exponent(rows, "adam_all", 128) is None  # one point is no line


def _run(m: int, runtime: float, **extra: Any) -> dict[str, Any]:
    row = {"method": "tsympocnet", "scenario": f"room_swap_{m}", "seed": 0, "n_agents": m,
           "runtime_s": runtime, "steps": 6000, "preset": "fast"}
    row.update(extra)
    return row


def test_scale_points_keep_the_newest_plan_of_each_size() -> None:
    runs = [_run(64, 500.0), _run(8, 40.0), _run(64, 300.0, preset="fast-large"),
            _run(8, 20.0, seed=1), _run(8, 3.0, method="ipopt"),
            {"method": "tsympocnet", "scenario": "room_swap_128", "seed": 0,
             "runtime_s": 720.0, "status": "killed"},
            _run(4, 60.0, scenario="maze")]
    points = pp.scale_points(runs)
    assert [(p["n_agents"], p["runtime_s"], p["preset"]) for p in points] == [
        (8, 40.0, "fast"), (64, 300.0, "fast-large")]


def test_scale_points_keep_runs_with_other_config_fields_apart() -> None:
    blocked = {"drone_width": 4, "neighbours": 8}
    runs = [_run(64, 500.0), _run(64, 90.0, overrides=blocked), _run(64, 200.0, neighbours=8),
            _run(128, 400.0, overrides=blocked), _run(128, 999.0, overrides={})]
    assert [p["runtime_s"] for p in pp.scale_points(runs)] == [500.0, 999.0]
    assert [p["runtime_s"] for p in pp.scale_points(runs, overrides=blocked)] == [90.0, 400.0]
    # a row from before --set names its neighbour list only
    assert [p["runtime_s"] for p in pp.scale_points(runs, overrides={"neighbours": 8})] == [
        200.0]
    assert [p["runtime_s"] for p in pp.scale_points(runs, presets=("fast-large",))] == []
    assert [p["runtime_s"] for p in pp.scale_points(runs, presets=("fast",))] == [500.0, 999.0]


def test_plot_loglog_writes_a_png(tmp_path: Any) -> None:
    result = {"rows": _rows(1.5), "fit_from": 32, "neighbours": 8, "n_times": 200,
              "device": "cpu"}
    points = [{"n_agents": m, "runtime_s": 0.5 * m ** 1.2, "steps": 6000, "preset": "fast"}
              for m in (8, 16, 32, 64)]
    path = pp.plot_loglog(result, {"default preset": points, "blocks": points[:2], "none": []},
                          str(tmp_path / "loglog.png"))
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    assert math.isclose(pp.fit_exponent(points, "runtime_s", 32), 1.2)
