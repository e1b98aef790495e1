"""What a scenario contains, the pipeline it gets, and cheap proofs that it has no solution.

The preset is chosen from the scenario's content, never from its name, so a renamed copy
of a built-in gets the built-in's pipeline:

- :func:`scenario_features`: dimension, room, obstacles by type, how many of the drones'
  straight start-goal lines (the rest-to-rest cubic of ``guesses.closed_form``) each type
  of obstacle blocks, how many pairs of those lines collide, drones, drag, velocity cost,
  non-zero boundary velocities;
- :func:`choose_preset`: a preset of ``planners.tsympocnet.presets`` and the reason;
- :func:`prove_infeasible`: reasons found before training that no plan can exist (a start
  or goal overlapping an obstacle, a wall or another drone's start or goal; a start and
  its goal in different connected parts of the free space).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage

from planners.guesses.closed_form import cubic_plan
from planners.tsympocnet.presets import LARGE_SWARM
from tsymp_env.checks import check_float, check_int
from tsymp_env.geometry import (
    clearances_numpy,
    obstacle_clearances,
    pair_clearances,
    static_clearances,
)
from tsymp_env.scenario import Box, Circle, Scenario, Segment

__all__ = ["Infeasibility", "ScenarioFeatures", "choose_preset", "prove_infeasible",
           "scenario_features"]

_TYPES = (Circle, Segment, Box)  # the column order of `obstacle_clearances`
_static = jax.jit(static_clearances)


@dataclass(frozen=True, kw_only=True)
class ScenarioFeatures:
    """What a scenario contains (see :func:`scenario_features`).

    Attributes:
        dim: 2 or 3.
        n_agents: Number of drones.
        has_room: Whether there are walls.
        n_circles: Number of circles (spheres in 3-D).
        n_segments: Number of wall segments.
        n_boxes: Number of boxes.
        blocked_by_circles: Drones whose straight start-goal line passes through a circle.
        blocked_by_segments: Drones whose straight line passes through a wall segment.
        blocked_by_boxes: Drones whose straight line passes through a box.
        blocked_by_walls: Drones whose straight line leaves the room.
        line_conflicts: Pairs of drones whose straight lines collide.
        drag: Drag coefficient k.
        velocity_cost: Weight c.
        moving_boundary: Whether some start or goal velocity is non-zero.
    """

    dim: int
    n_agents: int
    has_room: bool
    n_circles: int
    n_segments: int
    n_boxes: int
    blocked_by_circles: int
    blocked_by_segments: int
    blocked_by_boxes: int
    blocked_by_walls: int
    line_conflicts: int
    drag: float
    velocity_cost: float
    moving_boundary: bool

    @property
    def blocked_lines(self) -> int:
        """Drones whose straight line is blocked by some obstacle (walls excluded)."""
        return max(self.blocked_by_circles, self.blocked_by_segments, self.blocked_by_boxes)


@jax.jit
def _line_minima(positions: jax.Array, geometry, radius: float) -> tuple[jax.Array, jax.Array]:
    def one(w: jax.Array) -> tuple[jax.Array, jax.Array]:
        return obstacle_clearances(w, geometry, radius), pair_clearances(w, radius)

    obstacles, pairs = jax.lax.map(one, positions)
    return jnp.min(obstacles, axis=0), jnp.min(pairs, axis=0)


def scenario_features(scenario: Scenario, n_times: int = 201) -> ScenarioFeatures:
    """The features of `scenario` that choose its pipeline.

    Args:
        scenario: The scenario.
        n_times: Samples of the straight lines (the rest-to-rest cubic) checked.

    Raises:
        TypeError: If `scenario` is not a Scenario.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"`scenario` must be a Scenario, got {type(scenario).__name__}")
    counts = [sum(isinstance(o, t) for o in scenario.obstacles) for t in _TYPES]
    w = np.asarray(cubic_plan(scenario, n_times).positions)
    geometry = scenario.geometry()
    with jax.enable_x64(True):
        obstacles, pairs = (np.asarray(a) for a in _line_minima(jnp.asarray(w), geometry,
                                                                scenario.radius))
    blocked, start = [], 0
    for n in counts:  # columns: circles, then segments, then boxes
        blocked.append(int(np.sum(np.any(obstacles[:, start:start + n] < 0, axis=1))))
        start += n
    walls = 0
    if scenario.room is not None:
        room = scenario.room
        outside = (w - scenario.radius < room[:, 0]) | (w + scenario.radius > room[:, 1])
        walls = int(np.sum(np.any(outside, axis=(0, 2))))
    return ScenarioFeatures(
        dim=scenario.dim, n_agents=scenario.n_agents, has_room=scenario.room is not None,
        n_circles=counts[0], n_segments=counts[1], n_boxes=counts[2],
        blocked_by_circles=blocked[0], blocked_by_segments=blocked[1],
        blocked_by_boxes=blocked[2], blocked_by_walls=walls,
        line_conflicts=int(np.sum(pairs < 0)), drag=scenario.drag,
        velocity_cost=scenario.velocity_cost,
        moving_boundary=bool(np.any(scenario.start_velocities != 0)
                             or np.any(scenario.goal_velocities != 0)))


def choose_preset(scenario: Scenario) -> tuple[str, str]:
    """The preset of ``planners.tsympocnet.presets`` for `scenario`, and why.

    In order:

    1. straight lines blocked by wall segments or boxes: in 2-D with a room the grid-route
       guess ("fast-maze"), else the prioritised slot guess ("fast-swarm3d"; from
       :data:`LARGE_SWARM` drones "fast-swarm3d-large": the slots improved by the
       optimised guess, per-drone blocks, the penalty over each drone's neighbours);
    2. in 3-D, straight lines blocked by spheres: the slot guess, as in 1.;
    3. :data:`LARGE_SWARM` drones or more: the roundabout with the summed penalty
       ("fast-large");
    4. two or more drones, every straight line through a circle and some pair of lines
       colliding (drones swapping round a central obstacle): the roundabout of the
       four-agent crossing ("fast-four_agents");
    5. otherwise "fast".

    This reproduces the published defaults of every built-in (maze, swarm3d, four_agents,
    room swaps from 64 drones; "fast" for the rest) from their content alone.

    Returns:
        (preset name, reason).
    """
    f = scenario_features(scenario)
    walls = max(f.blocked_by_segments, f.blocked_by_boxes)
    if walls:
        kind = " and ".join(k for k, n in (("wall segments", f.blocked_by_segments),
                                           ("boxes", f.blocked_by_boxes)) if n)
        what = f"{walls} of {f.n_agents} straight lines blocked by {kind}"
        if f.dim == 2 and f.has_room:
            return "fast-maze", f"{what} in a 2-D room: grid routes"
        return _slots(f, f"{what} ({f.dim}-D{'' if f.has_room else ', no room'})")
    if f.dim == 3 and f.blocked_by_circles:
        return _slots(f, f"{f.blocked_by_circles} of {f.n_agents} straight lines blocked by "
                         f"spheres (3-D)")
    if f.n_agents >= LARGE_SWARM:
        return "fast-large", (f"{f.n_agents} drones (>= {LARGE_SWARM}): optimised bump guess, "
                              f"per-drone blocks, summed penalty over neighbours")
    if f.n_agents >= 2 and f.blocked_by_circles == f.n_agents and f.line_conflicts:  # 2-D
        return "fast-four_agents", (f"all {f.n_agents} straight lines through a circle and "
                                    f"{f.line_conflicts} colliding pairs: roundabout")
    reason = "no straight line blocked by a wall segment or box"
    if f.blocked_by_circles:
        reason = f"{f.blocked_by_circles} straight line(s) blocked by circles only"
    return "fast", f"{reason}, {f.n_agents} drone(s)"


def _slots(f: ScenarioFeatures, what: str) -> tuple[str, str]:
    """The slot-guess preset for `f`'s size, and why."""
    if f.n_agents >= LARGE_SWARM:
        return "fast-swarm3d-large", (f"{what}, {f.n_agents} drones (>= {LARGE_SWARM}): "
                                      f"slots, then the optimised bump guess, per-drone "
                                      f"blocks, penalty over neighbours")
    return "fast-swarm3d", f"{what}: slots"


class Infeasibility(NamedTuple):
    """A reason, found before planning, why `scenario` has no solution.

    Attributes:
        kind: "overlap" (a start or goal overlapping an obstacle, a wall or another
            drone's start or goal) or "disconnected" (start and goal in different
            connected parts of the free space).
        drone: The drone concerned.
        obstacle: Index into ``scenario.obstacles`` of the obstacle involved (the nearest
            one to the cut-off point for "disconnected"), or None (a wall, another drone).
        message: A sentence for the user.
    """

    kind: str
    drone: int
    obstacle: int | None
    message: str


def _columns(scenario: Scenario) -> list[tuple[int, str]]:
    return [(n, t.__name__.lower()) for t in _TYPES
            for n, o in enumerate(scenario.obstacles) if isinstance(o, t)]


def _name(scenario: Scenario, column: int) -> tuple[int, str]:
    index, kind = _columns(scenario)[column]
    return index, f"obstacles[{index}] ({kind})"


def _overlaps(scenario: Scenario, radius: float) -> list[Infeasibility]:
    out = []
    m = scenario.n_agents
    # The scenario's own check (compiled when it was built) on the starts and the goals.
    c = [clearances_numpy(w, scenario.geometry(), radius)
         for w in (scenario.starts, scenario.goals)]
    h = np.concatenate([x["obstacles"] for x in c])
    walls = np.concatenate([x["walls"] for x in c])
    labels = [f"start {w.tolist()}" for w in scenario.starts] + [
        f"goal {w.tolist()}" for w in scenario.goals]
    for n in range(2 * m):
        drone = n % m
        if h.shape[1] and h[n].min() < 0:
            index, name = _name(scenario, int(np.argmin(h[n])))
            out.append(Infeasibility("overlap", drone, index, f"drone {drone}'s {labels[n]} "
                                     f"overlaps {name} (clearance {h[n].min():.4g})"))
        elif walls.shape[1] and walls[n].min() < 0:
            out.append(Infeasibility("overlap", drone, None, f"drone {drone}'s {labels[n]} "
                                     f"overlaps a wall of the room (clearance "
                                     f"{walls[n].min():.4g})"))
    # Starts against starts and goals against goals (the same time, t = 0 or T).
    for key, block in (("start", scenario.starts), ("goal", scenario.goals)):
        d = np.linalg.norm(block[:, None] - block[None], axis=-1) - 2 * radius
        d[np.diag_indices(m)] = np.inf
        for i, j in zip(*np.nonzero(np.triu(d < 0))):
            out.append(Infeasibility("overlap", int(i), None, f"drone {i}'s {key} overlaps "
                                     f"drone {j}'s {key} (clearance {d[i, j]:.4g})"))
    return out


def _free_cells(scenario: Scenario, radius: float, max_cells: int
                ) -> tuple[np.ndarray, np.ndarray, float]:
    """Cells that may hold a free point (clearance >= -half diagonal: 1-Lipschitz)."""
    pts = np.concatenate([scenario.starts, scenario.goals])
    if scenario.room is not None:
        low, high = scenario.room[:, 0], scenario.room[:, 1]
    else:  # open space: a box round everything with a free ring to go round it
        corners = [pts]
        for o in scenario.obstacles:
            if isinstance(o, Circle):
                corners += [o.center - o.radius, o.center + o.radius]
            elif isinstance(o, Segment):
                corners += [np.minimum(o.start, o.end) - o.half_width,
                            np.maximum(o.start, o.end) + o.half_width]
            else:
                corners += [o.low, o.high]
        corners = np.vstack([np.atleast_2d(c) for c in corners])
        pad = 4 * radius + 0.05 * np.ptp(corners, axis=0).max()
        low, high = corners.min(axis=0) - pad, corners.max(axis=0) + pad
    cell = float(np.prod(high - low) / max_cells) ** (1.0 / scenario.dim)
    shape = tuple(int(math.ceil(s)) for s in (high - low) / cell)
    axes = [low[d] + cell * (np.arange(shape[d]) + 0.5) for d in range(scenario.dim)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, scenario.dim)
    with jax.enable_x64(True):
        h = np.asarray(_static(jnp.asarray(centres), scenario.geometry(), radius))
    free = (h >= -0.5 * cell * math.sqrt(scenario.dim)).reshape(shape)
    return free, low, cell


def _components(scenario: Scenario, radius: float, max_cells: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Component labels of the starts and the goals, and each component's size in cells."""
    free, low, cell = _free_cells(scenario, radius, max_cells)
    labels, _ = ndimage.label(free, structure=np.ones((3,) * scenario.dim))
    sizes = np.bincount(labels.ravel())

    def at(points: np.ndarray) -> np.ndarray:
        idx = np.clip(((points - low) / cell).astype(int), 0, np.array(free.shape) - 1)
        return labels[tuple(idx.T)]

    return at(scenario.starts), at(scenario.goals), sizes


def prove_infeasible(scenario: Scenario, *, margin: float = 0.0, max_cells: int | None = None
                     ) -> list[Infeasibility]:
    """Reasons, cheap to find, why `scenario` has no feasible plan (empty: none found).

    The connectivity check is a proof: a cell is kept free when its centre's clearance is
    at least minus half the cell's diagonal (clearances are 1-Lipschitz, so every cell
    holding a free point is kept), and cells touching at a face, edge or corner are
    connected; so a continuous free path from a start to its goal always has a path of
    kept cells, and a start and goal in different components have none. An empty list
    proves nothing. Runs in well under a second once compiled.

    Args:
        scenario: The scenario.
        margin: Safety margin >= 0 added to the drones' radius (as a planner's margin):
            the proof is for the inflated drones.
        max_cells: Grid size of the flood fill (default 40 000 in 2-D, 125 000 in 3-D).

    Raises:
        TypeError: If `scenario` is not a Scenario.
        ValueError: If `margin` is negative or `max_cells` not an int >= 64.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"`scenario` must be a Scenario, got {type(scenario).__name__}")
    check_float("margin", margin, minimum=0)
    if max_cells is None:
        max_cells = 40_000 if scenario.dim == 2 else 125_000
    max_cells = check_int("max_cells", max_cells, minimum=64)
    radius = scenario.radius + float(margin)
    out = _overlaps(scenario, radius)
    if out or not scenario.obstacles:  # a room alone is convex: always connected
        return out
    starts, goals, sizes = _components(scenario, radius, max_cells)
    cut = np.flatnonzero(starts != goals)
    if not cut.size:
        return out
    # Would a point (radius 0) get through? Then the gaps are narrower than the drone.
    s0, g0, _ = _components(scenario, 0.0, max_cells)
    size = "" if not margin else f" (radius {scenario.radius:.4g} + margin {margin:.4g})"
    for i in cut:
        goal_side = sizes[goals[i]] <= sizes[starts[i]]
        point = scenario.goals[i] if goal_side else scenario.starts[i]
        h = clearances_numpy(point[None], scenario.geometry(), radius)["obstacles"][0]
        index, name = _name(scenario, int(np.argmin(h)))
        which = "goal" if goal_side else "start"
        why = (f"the gaps are narrower than the drone (2 * radius = {2 * radius:.4g}; a point "
               f"would get through)" if s0[i] == g0[i] else "it is enclosed")
        out.append(Infeasibility(
            "disconnected", int(i), index,
            f"drone {i} cannot reach its goal {scenario.goals[i].tolist()} from its start "
            f"{scenario.starts[i].tolist()}: no free path at radius {radius:.4g}{size}; its "
            f"{which} is cut off by {name} and the obstacles next to it: {why}"))
    return out
