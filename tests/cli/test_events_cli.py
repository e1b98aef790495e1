"""`tsymp evaluate ... --events FILE.json` and `tsymp rollout ... --events FILE.json`."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from needs import needs_extra

from planners.cli import main
from planners.guesses.closed_form import cubic_plan
from planners.plan import save_plan
from tsymp_env import AddObstacle, Circle, Disable, Scenario, SetGoal, save_scenario
from tsymp_env.render import Renderer, _event_state


def lanes() -> Scenario:
    """Two drones on parallel lanes (y = 0 and y = 0.5) in a 2 x 2 room, T = 2."""
    return Scenario(name="lanes", dim=2, horizon=2.0, radius=0.02, room=[[-1, 1], [-1, 1]],
                    starts=[[-0.5, 0.0], [-0.5, 0.5]], goals=[[0.5, 0.0], [0.5, 0.5]])


ON_LANE_0 = [{"time": 0.5, "type": "add_obstacle",
              "obstacle": {"type": "circle", "center": [0.2, 0.0], "radius": 0.05}}]


def write(path, data):
    path.write_text(json.dumps(data))
    return str(path)


def test_evaluate_with_an_obstacle_on_the_plan_fails_the_replay(tmp_path, capsys):
    plan = tmp_path / "plan.npz"
    save_plan(cubic_plan(lanes(), 401), plan)
    events = write(tmp_path / "events.json", ON_LANE_0)
    args = ["evaluate", "--plan", str(plan), "--policy", "replay", "--episodes", "1"]
    assert main([*args, "--out", str(tmp_path / "plain")]) == 0
    assert main([*args, "--events", events, "--out", str(tmp_path / "ev")]) == 0
    assert "1 event(s) from" in capsys.readouterr().out
    plain = json.loads((tmp_path / "plain" / "evaluation.json").read_text())
    ev = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert plain["episodes"][0]["success"] and plain["episodes"][0]["collision_steps"] == 0
    assert not ev["episodes"][0]["success"] and ev["episodes"][0]["collision_steps"] > 0
    assert ev["config"]["events"][0]["obstacle"]["center"] == [0.2, 0.0]


def test_rollout_prints_the_world_scores(tmp_path, capsys):
    scenario = tmp_path / "lanes.json"
    save_scenario(lanes(), scenario)
    events = write(tmp_path / "ev.json", [{"time": 0.2, "type": "disable", "agent": 1}])
    assert main(["rollout", "--scenario", str(scenario), "--policy", "zero", "--events",
                 events]) == 0
    out = capsys.readouterr().out
    assert "events_fired             1" in out and "disabled                 1" in out


@pytest.mark.parametrize(("data", "match"), [
    ([{"time": 9.0, "type": "disable", "agent": 0}], r"events\[0\].time` \(Disable\) must lie "
                                                      r"in \[0, T\]"),
    ([{"time": 1.0, "type": "jump"}], r"`events\[0\].type` must be one of"),
    ({"time": 1.0}, "must be a JSON list of events"),
])
def test_bad_event_files_exit_with_a_clear_error(tmp_path, capsys, data, match):
    scenario = tmp_path / "lanes.json"
    save_scenario(lanes(), scenario)
    events = write(tmp_path / "bad.json", data)
    assert main(["rollout", "--scenario", str(scenario), "--events", events]) == 2
    assert re.search(match, capsys.readouterr().err)


def test_frames_show_the_events():
    s = lanes().replace(events=())
    r = Renderer(s, size=128)
    w = s.starts.copy()
    events = (AddObstacle(time=0.5, obstacle=Circle(center=[0.0, -0.5], radius=0.2)),
              SetGoal(time=0.5, agent=0, goal=[-0.8, -0.8]), Disable(time=0.5, agent=1))
    before = r.draw(w, 0.4, **_event_state(s, events, 0.4))
    after = r.draw(w, 0.6, **_event_state(s, events, 0.6))
    np.testing.assert_array_equal(before, r.draw(w, 0.4))  # nothing has fired yet
    cx, cy = r._to_pixels(np.array([0.0, -0.5]), 0).astype(int)
    assert tuple(after[cy, cx]) != tuple(before[cy, cx])  # the obstacle appeared
    px, py = r._to_pixels(s.starts[1], 0).astype(int)
    assert tuple(after[py, px]) == (120, 120, 120)  # drone 1 is grey
    assert tuple(before[py, px]) != (120, 120, 120)
    gx, gy = r._to_pixels(s.goals[0], 0).astype(int)
    nx, ny = r._to_pixels(np.array([-0.8, -0.8]), 0).astype(int)
    colour = tuple(int(c) for c in r._colours[0])
    near = lambda img, x, y: any(tuple(img[y + dy, x + dx]) == colour  # noqa: E731
                                 for dx in (-1, 0, 1) for dy in (-1, 0, 1))
    assert near(before, gx, gy) and not near(before, nx, ny)
    assert near(after, nx, ny) and not near(after, gx, gy)  # the goal marker moved


def test_gif_of_a_rollout_with_events(tmp_path):
    imageio = needs_extra("imageio", "render")
    scenario = tmp_path / "lanes.json"
    save_scenario(lanes(), scenario)
    events = write(tmp_path / "ev.json", ON_LANE_0)
    gif = tmp_path / "out.gif"
    assert main(["rollout", "--scenario", str(scenario), "--policy", "zero", "--events",
                 events, "--gif", str(gif)]) == 0
    frames = imageio.v2.mimread(gif)
    assert len(frames) > 2 and not np.array_equal(frames[0], frames[-1])


def test_evaluate_replan_takes_a_detour_and_follow_ups_only_when_asked(tmp_path):
    from planners.cli import build_parser
    from planners.commands.evaluate import POLICY_BUILDERS
    from planners.policies.detour import RouteDetour

    plan = cubic_plan(lanes(), 401)
    path = tmp_path / "plan.npz"
    save_plan(plan, path)
    base = ["evaluate", "--plan", str(path), "--policy", "replan"]
    for extra, detour, followups in (([], type(None), 0),
                                     (["--detour", "--followups", "2"], RouteDetour, 2)):
        args = build_parser().parse_args([*base, *extra])
        policy = POLICY_BUILDERS["replan"](args, plan, lanes())
        assert isinstance(policy.detour, detour) and policy.followups == followups
