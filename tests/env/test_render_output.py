"""Renderer: what is drawn where, both render modes, 3-D projections, GIF output."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
from needs import needs_extra

from tsymp_env import DroneSwarmEnv, Scenario, make_scenario
from tsymp_env.render import Renderer, agent_colours, save_trajectory_gif

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def _pixel(renderer, point, panel=0):
    x, y = renderer._to_pixels(np.asarray(point, np.float64), panel)
    return int(round(x)), int(round(y))


def test_frame_draws_drones_obstacles_walls_to_scale():
    s = make_scenario("single_obstacle")
    r = Renderer(s, size=256)
    frame = r.draw(np.array([[-0.3, 0.3]]), 1.5)
    assert frame.shape == (r.height, r.width, 3) and frame.dtype == np.uint8
    x, y = _pixel(r, [-0.3, 0.3])
    np.testing.assert_array_equal(frame[y, x], agent_colours(1)[0])  # the drone
    cx, cy = _pixel(r, [0.0, 0.0])
    grey = frame[cy, cx]
    assert grey[0] == grey[1] < 200  # the circle obstacle (grey)
    # The circle has radius 0.15: grey 0.14 from its centre, background 0.16 away.
    assert tuple(frame[_pixel(r, [0.14, 0.0])[::-1]]) == tuple(grey)
    assert tuple(frame[_pixel(r, [0.16, 0.0])[::-1]]) == (250, 250, 250)
    # The drone has radius 0.05: coloured 0.04 from its centre, not at 0.06.
    np.testing.assert_array_equal(frame[_pixel(r, [-0.26, 0.3])[::-1]], agent_colours(1)[0])
    assert tuple(frame[_pixel(r, [-0.24, 0.3])[::-1]]) == (250, 250, 250)
    wx, wy = _pixel(r, [s.room[0, 0], 0.0])
    assert frame[wy, wx - 1:wx + 2].max(axis=-1).min() < 100  # the left wall


def test_trails_are_drawn_and_fade():
    s = make_scenario("four_agents")
    r = Renderer(s, size=256)
    trail = np.linspace(s.starts, s.starts * 0.2, 20)
    plain = r.draw(trail[-1], 2.0)
    with_trail = r.draw(trail[-1], 2.0, trails=trail)
    assert np.sum(np.any(plain != with_trail, axis=-1)) > 50
    colour = agent_colours(4)[0].astype(int)
    old = with_trail[_pixel(r, trail[1, 0])[::-1]].astype(int)
    new = with_trail[_pixel(r, trail[-3, 0])[::-1]].astype(int)
    assert np.abs(new - colour).sum() < np.abs(old - colour).sum()  # older is paler


def test_3d_is_two_projections_side_by_side():
    s = make_scenario("swarm3d")
    r = Renderer(s, size=200)
    assert r.width > r.height == 200
    frame = r.draw(s.starts, 0.0)
    colour = agent_colours(100)[7]
    for panel in (0, 1):
        x, y = _pixel(r, s.starts[7], panel)
        patch = frame[y - 1:y + 2, x - 1:x + 2].reshape(-1, 3)
        assert np.any(np.all(patch == colour, axis=-1)), panel  # drone 7 in both views


def test_bad_inputs():
    s = make_scenario("four_agents")
    with pytest.raises(ValueError, match=r"`size` must be an int >= 64, got 10"):
        Renderer(s, size=10)
    r = Renderer(s, size=128)
    with pytest.raises(ValueError, match=r"`positions` must have shape \(4, 2\)"):
        r.draw(np.zeros((3, 2)), 0.0)
    with pytest.raises(ValueError, match=r"`trails` must have shape \(K, 4, 2\)"):
        r.draw(np.zeros((4, 2)), 0.0, trails=np.zeros((5, 4, 3)))


@pytest.mark.parametrize("scenario", ["maze", "swarm3d"])
def test_env_rgb_array_and_human(scenario):
    env = DroneSwarmEnv(scenario, render_mode="rgb_array", max_steps=5)
    env.reset(seed=0)
    first = env.render()
    env.step({a: env.action_space(a).high for a in env.agents})
    second = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and not np.array_equal(first, second)
    env.close()
    human = DroneSwarmEnv(scenario, render_mode="human", max_steps=5)
    human.reset(seed=0)
    assert human.render() is None
    human.close()


def test_render_without_mode_warns():
    env = DroneSwarmEnv("maze")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match=r"render\(\) called without a render_mode"):
        assert env.render() is None


def test_save_trajectory_gif(tmp_path):
    imageio = needs_extra("imageio.v2", "render")
    s = Scenario(name="pair", dim=2, horizon=1.0, radius=0.05, room=[[-1, 1], [-1, 1]],
                 starts=[[-0.5, 0.0], [0.5, 0.0]], goals=[[0.5, 0.0], [-0.5, 0.0]])
    times = np.linspace(0.0, 1.0, 50)
    positions = np.linspace(s.starts, s.goals, 50)
    path = save_trajectory_gif(s, times, positions, tmp_path / "a.gif", fps=10, max_frames=12,
                               size=96)
    frames = imageio.mimread(path)
    assert len(frames) == 12 and frames[0].shape[:2] == (96, 96)
    with pytest.raises(ValueError, match=r"`times` must have shape \(50,\)"):
        save_trajectory_gif(s, times[:-1], positions, tmp_path / "b.gif")
    with pytest.raises(ValueError, match=r"`positions` must have shape \(K, 2, 2\)"):
        save_trajectory_gif(s, times, positions[:, :1], tmp_path / "b.gif")
    with pytest.raises(ValueError, match=r"`max_frames` must be an int >= 1"):
        save_trajectory_gif(s, times, positions, tmp_path / "b.gif", max_frames=0)
    with pytest.raises(ValueError, match=r"`fps` must be a finite number > 0, got 0"):
        save_trajectory_gif(s, times, positions, tmp_path / "b.gif", fps=0)


def test_gif_without_imageio_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    s = make_scenario("single_obstacle")
    with pytest.raises(ImportError, match=r"install the `render` extra"):
        save_trajectory_gif(s, np.linspace(0, 1, 3), np.zeros((3, 1, 2)), tmp_path / "x.gif")
