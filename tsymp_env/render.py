"""Pygame drawing of a scenario and its drones, and animated GIFs of trajectories.

:class:`Renderer` draws one frame (walls, obstacles to scale, goals, fading trails,
drones as discs of radius C_d in one colour per agent, a time stamp) into an RGB
array; 3-D scenarios are drawn as two orthogonal projections side by side (x-y seen
from above, x-z seen from the side). It works headless (``SDL_VIDEODRIVER=dummy``):
frames are drawn on an off-screen surface and a window is opened only by
:meth:`Renderer.show` (``render_mode="human"``). :func:`save_trajectory_gif` animates
a whole trajectory, for example a planner's plan. Events show as they fire: an
obstacle appears, a goal marker moves, a disabled drone turns grey.
"""

from __future__ import annotations

import colorsys
import os
from typing import Any

import numpy as np

from tsymp_env.checks import check_float, check_int
from tsymp_env.scenario import Box, Circle, Scenario, Segment

__all__ = ["Renderer", "agent_colours", "save_trajectory_gif"]

_BACKGROUND = (250, 250, 250)
_WALL = (40, 40, 40)
_OBSTACLE = (150, 150, 160)
_TEXT = (20, 20, 20)
_DISABLED = (120, 120, 120)
_MARGIN = 0.06  # of the drawn extent, on every side


def _pygame() -> Any:
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as err:  # pragma: no cover - pygame-ce is a core dependency
        raise ImportError("rendering needs pygame: pip install pygame-ce") from err
    return pygame


def agent_colours(n_agents: int) -> np.ndarray:
    """Distinct RGB colours, uint8 (n_agents, 3): hues spread around the colour wheel."""
    hues = (np.arange(n_agents) * 0.618033988749895) % 1.0  # golden-ratio spacing
    rgb = [colorsys.hsv_to_rgb(h, 0.75, 0.85) for h in hues]
    return (np.array(rgb) * 255).astype(np.uint8)


def _extent(scenario: Scenario) -> np.ndarray:
    """World bounds to draw, shape (dim, 2): the room, else everything plus a margin."""
    if scenario.room is not None:
        lo, hi = scenario.room[:, 0].copy(), scenario.room[:, 1].copy()
    else:
        pts = [scenario.starts, scenario.goals]
        for o in scenario.obstacles:
            if isinstance(o, Circle):
                pts.append(np.stack([o.center - o.radius, o.center + o.radius]))
            elif isinstance(o, Box):
                pts.append(np.stack([o.low, o.high]))
            else:
                pts.append(np.stack([o.start, o.end]))
        pts = np.concatenate(pts)
        lo, hi = pts.min(0) - scenario.radius, pts.max(0) + scenario.radius
    pad = _MARGIN * np.max(hi - lo)
    return np.stack([lo - pad, hi + pad], axis=-1)


class Renderer:
    """Draws frames of one scenario.

    Args:
        scenario: What to draw.
        size: Height in pixels of each panel (a 3-D scenario has two panels side by side).
        human: Open a window in :meth:`show`.
        fps: Frame rate of the window in human mode.
    """

    def __init__(self, scenario: Scenario, *, size: int = 512, human: bool = False,
                 fps: int = 20) -> None:
        size = check_int("size", size, minimum=64)  # pixels
        self.scenario = scenario
        self.human = human
        self.fps = fps
        self._pg = _pygame()
        self._pg.font.init()
        self._font = self._pg.font.Font(None, max(14, size // 24))
        ext = _extent(scenario)
        # Panels: (horizontal axis, vertical axis) of each projection.
        self._axes = [(0, 1)] if scenario.dim == 2 else [(0, 1), (0, 2)]
        spans = [max(ext[a, 1] - ext[a, 0], ext[b, 1] - ext[b, 0]) for a, b in self._axes]
        self._scale = size / max(spans)  # one scale for all panels: everything to scale
        self._panel_sizes = [(int(np.ceil((ext[a, 1] - ext[a, 0]) * self._scale)),
                              int(np.ceil((ext[b, 1] - ext[b, 0]) * self._scale)))
                             for a, b in self._axes]
        self._ext = ext
        self.width = sum(w for w, _ in self._panel_sizes)
        self.height = max(h for _, h in self._panel_sizes)
        self._colours = agent_colours(scenario.n_agents)
        self._background = self._draw_static()
        self._bare = self._draw_static(goals=False)
        self._window = None
        self._clock = None

    # ------------------------------------------------------------ geometry
    def _to_pixels(self, points: np.ndarray, panel: int) -> np.ndarray:
        """World points (..., dim) -> pixel coordinates (..., 2) in `panel`'s area."""
        a, b = self._axes[panel]
        x0 = sum(w for w, _ in self._panel_sizes[:panel])
        px = x0 + (points[..., a] - self._ext[a, 0]) * self._scale
        py = self.height - (points[..., b] - self._ext[b, 0]) * self._scale
        return np.stack([px, py], axis=-1)

    def _radius_px(self, r: float) -> int:
        return max(1, int(round(r * self._scale)))

    def _draw_static(self, goals: bool = True) -> Any:
        pg, s = self._pg, self.scenario
        surf = pg.Surface((self.width, self.height))
        surf.fill(_BACKGROUND)
        for p in range(len(self._axes)):
            a, b = self._axes[p]
            x0 = sum(w for w, _ in self._panel_sizes[:p])
            if p:
                pg.draw.line(surf, _WALL, (x0, 0), (x0, self.height), 1)
            if s.room is not None:
                lo = self._to_pixels(s.room[:, 0], p)
                hi = self._to_pixels(s.room[:, 1], p)
                rect = pg.Rect(lo[0], hi[1], hi[0] - lo[0], lo[1] - hi[1])
                pg.draw.rect(surf, _WALL, rect, max(2, self.height // 200))
            for o in s.obstacles:
                self._draw_obstacle(surf, o, p)
            label = "x-y" if len(self._axes) == 1 else ("x-y (top)", "x-z (side)")[p]
            surf.blit(self._font.render(label, True, _TEXT), (x0 + 6, self.height - 22))
        if goals:
            self._draw_goals(surf, s.goals)
        return surf

    def _draw_goals(self, surf: Any, goals: np.ndarray) -> None:
        pg, s = self._pg, self.scenario
        for i, g in enumerate(goals):
            for p in range(len(self._axes)):
                x, y = self._to_pixels(g, p)
                r = max(3, self._radius_px(s.radius))
                col = tuple(int(c) for c in self._colours[i])
                pg.draw.line(surf, col, (x - r, y - r), (x + r, y + r), 2)
                pg.draw.line(surf, col, (x - r, y + r), (x + r, y - r), 2)

    def _draw_obstacle(self, surf: Any, o: Any, panel: int) -> None:
        pg = self._pg
        if isinstance(o, Circle):
            pg.draw.circle(surf, _OBSTACLE, self._to_pixels(o.center, panel),
                           self._radius_px(o.radius))
        elif isinstance(o, Box):
            lo, hi = self._to_pixels(o.low, panel), self._to_pixels(o.high, panel)
            pg.draw.rect(surf, _OBSTACLE, pg.Rect(lo[0], hi[1], max(1, hi[0] - lo[0]),
                                                  max(1, lo[1] - hi[1])))
        elif isinstance(o, Segment):
            p0, p1 = self._to_pixels(o.start, panel), self._to_pixels(o.end, panel)
            r = self._radius_px(o.half_width)
            pg.draw.line(surf, _OBSTACLE, p0, p1, 2 * r)
            pg.draw.circle(surf, _OBSTACLE, p0, r)
            pg.draw.circle(surf, _OBSTACLE, p1, r)

    # ------------------------------------------------------------- frames
    def draw(self, positions: np.ndarray, time: float,
             trails: np.ndarray | None = None, *, goals: np.ndarray | None = None,
             disabled: np.ndarray | None = None, obstacles: tuple = ()) -> np.ndarray:
        """One frame.

        Args:
            positions: Drone centres, shape (n_agents, dim).
            time: Time stamp to print.
            trails: Earlier positions, oldest first, shape (K, n_agents, dim), drawn as
                lines fading towards the background with age.
            goals: Current goals, shape (n_agents, dim); None for the scenario's.
            disabled: Disabled drones (drawn grey), bool (n_agents,); None for none.
            obstacles: Obstacles that appeared (drawn beside the scenario's).

        Returns:
            RGB image, uint8 (height, width, 3).
        """
        pg, s = self._pg, self.scenario
        positions = np.asarray(positions, np.float64)
        if positions.shape != (s.n_agents, s.dim):
            raise ValueError(f"`positions` must have shape ({s.n_agents}, {s.dim}), "
                             f"got {positions.shape}")
        surf = (self._background if goals is None else self._bare).copy()
        for o in obstacles:
            for p in range(len(self._axes)):
                self._draw_obstacle(surf, o, p)
        if goals is not None:
            self._draw_goals(surf, np.asarray(goals, np.float64))
        bg = np.array(_BACKGROUND, np.float64)
        if trails is not None and len(trails) > 1:
            trails = np.asarray(trails, np.float64)
            if trails.ndim != 3 or trails.shape[1:] != positions.shape:
                raise ValueError(f"`trails` must have shape (K, {s.n_agents}, {s.dim}), "
                                 f"got {trails.shape}")
            n = len(trails)
            for p in range(len(self._axes)):
                px = self._to_pixels(trails, p)
                for k in range(n - 1):
                    fade = (k + 1) / n
                    cols = (bg + fade * (self._colours - bg)).astype(int)
                    for i in range(s.n_agents):
                        pg.draw.line(surf, cols[i], px[k, i], px[k + 1, i], 2)
        r = self._radius_px(s.radius)
        for p in range(len(self._axes)):
            px = self._to_pixels(positions, p)
            order = range(s.n_agents)
            if s.dim == 3:  # farther drones first so nearer ones are drawn on top
                depth = positions[:, 2] if p == 0 else -positions[:, 1]
                order = np.argsort(depth, kind="stable")
            for i in order:
                grey = disabled is not None and disabled[i]
                pg.draw.circle(surf, _DISABLED if grey else self._colours[i], px[i], r)
        stamp = self._font.render(f"{s.name}   t = {time:6.2f} / {s.horizon:g}", True, _TEXT)
        surf.blit(stamp, (6, 4))
        return np.ascontiguousarray(pg.surfarray.array3d(surf).transpose(1, 0, 2))

    def show(self, frame: np.ndarray) -> None:
        """Shows `frame` in a window (human mode), at most `fps` frames per second."""
        pg = self._pg
        if self._window is None:
            pg.display.init()
            self._window = pg.display.set_mode((self.width, self.height))
            pg.display.set_caption(f"tsymp: {self.scenario.name}")
            self._clock = pg.time.Clock()
        pg.event.pump()
        self._window.blit(pg.surfarray.make_surface(frame.transpose(1, 0, 2)), (0, 0))
        pg.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        """Closes the window, if one was opened."""
        if self._window is not None:
            self._pg.display.quit()
            self._window = None


def save_trajectory_gif(scenario: Scenario, times: np.ndarray, positions: np.ndarray,
                        path: str | os.PathLike[str], *, fps: int = 20, max_frames: int = 120,
                        size: int = 384, trail: float = 0.25, events: tuple = ()) -> str:
    """Writes an animated GIF of a trajectory.

    Args:
        scenario: The scenario the trajectory lives in.
        times: Sample times, shape (K,).
        positions: Drone centres, shape (K, n_agents, dim).
        path: Output file.
        fps: Frames per second of the animation.
        max_frames: Frames drawn at most (samples are thinned evenly, last one kept).
        size: Panel height in pixels.
        trail: Length of the fading trail as a fraction of the whole trajectory.
        events: Events of the episode (:mod:`tsymp_env.events`), shown from their time on
            (appearing obstacles, moving goal markers, grey disabled drones).

    Returns:
        The path written.

    Raises:
        ImportError: Without imageio (install the `render` extra).
        ValueError: On inconsistent shapes.
    """
    try:
        import imageio.v2 as imageio
    except ImportError as err:
        raise ImportError("save_trajectory_gif needs imageio: install the `render` extra, "
                          "pip install 'tsymp[render]'") from err
    times = np.asarray(times, np.float64)
    positions = np.asarray(positions, np.float64)
    if positions.ndim != 3 or positions.shape[1:] != scenario.starts.shape:
        raise ValueError(f"`positions` must have shape (K, {scenario.n_agents}, {scenario.dim}), "
                         f"got {positions.shape}")
    if times.shape != (positions.shape[0],):
        raise ValueError(f"`times` must have shape ({positions.shape[0]},), got {times.shape}")
    max_frames = check_int("max_frames", max_frames, minimum=1)
    fps = check_float("fps", fps, minimum=0, exclusive=True)
    renderer = Renderer(scenario, size=size)
    n = positions.shape[0]
    frames_idx = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    span = max(2, int(round(trail * n)))
    frames = []
    for k in frames_idx:
        first = max(0, k - span)
        past = positions[np.unique(np.linspace(first, k, min(24, k - first + 1)).round()
                                   .astype(int))]
        frames.append(renderer.draw(positions[k], float(times[k]), trails=past,
                                    **_event_state(scenario, events, float(times[k]))))
    path = os.fspath(path)
    imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
    return path


def _event_state(scenario: Scenario, events: tuple, time: float) -> dict[str, Any]:
    """The draw arguments of the world at `time` under `events` (none without events)."""
    if not events:
        return {}
    from tsymp_env.events import FIRE_TOLERANCE, AddObstacle, Disable, SetGoal

    goals = np.array(scenario.goals)
    disabled = np.zeros(scenario.n_agents, bool)
    obstacles = []
    for e in sorted(events, key=lambda e: e.time):
        if e.time > time + FIRE_TOLERANCE:
            break
        if isinstance(e, AddObstacle):
            obstacles.append(e.obstacle)
        elif isinstance(e, SetGoal):
            goals[e.agent] = e.goal
        elif isinstance(e, Disable):
            disabled[e.agent] = True
    return {"goals": goals, "disabled": disabled, "obstacles": tuple(obstacles)}
