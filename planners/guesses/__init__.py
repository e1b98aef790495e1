"""Initial guesses from one family of paths: the cubic Hermite path plus bumps.

Every drone flies the cubic Hermite path between its boundary states plus an offset
times sin^2(pi t / T), or offsets times J bump shapes (:func:`bump_paths`,
:func:`bump_basis`). Three ways to pick the offsets:

- the "roundabout" (:func:`roundabout_paths`, shared by the IPOPT baseline and
  TSympOCNet): every drone to its right by ``amplitude`` times its straight-line
  distance. When all drones cross the middle of a room at once (the room swap), this
  turns the head-on jam into one rotating flow: issue #4 measured that IPOPT converged
  from it every time, and from a perturbed straight line often not;
- the "slots" (:func:`slot_offsets`): prioritised planning, drone by drone, over lattice
  offsets that keep every path clear of the obstacles and of the drones placed before
  it (the 3-D swarm's guess);
- the "optimised" (:func:`optimised_offsets`): the least control cost over J shapes per
  drone that keeps a margin at sample times, by L-BFGS-B from the roundabout (the
  large-swarm guess of ``fast-large``).

Beside them: the grid router for 2-D and 3-D (:mod:`planners.guesses.grid`: the
TSympOCNet maze routes and the IPOPT baseline's grid guess), the timing both use
(:mod:`planners.guesses.timing`: the Hermite basis and its rest-to-rest profile
3 tau^2 - 2 tau^3), and plans known in closed form (:mod:`planners.guesses.closed_form`).
"""

from planners.guesses.closed_form import cubic_plan, held_control_plan
from planners.guesses.grid import (
    best_routes,
    grid_edges,
    grid_points,
    grid_routes,
    nearest_free,
    polyline_at,
    route_cost,
    route_states,
    shortest_grid_paths,
    smooth_route,
)
from planners.guesses.optimised import OptimisedGuess, optimised_offsets
from planners.guesses.paths import (
    bump_basis,
    bump_paths,
    hermite_paths,
    right_normals,
    roundabout_offsets,
    roundabout_paths,
)
from planners.guesses.slots import slot_offsets
from planners.guesses.timing import hermite_basis, rest_to_rest

__all__ = ["OptimisedGuess", "best_routes", "bump_basis", "bump_paths", "cubic_plan",
           "grid_edges", "grid_points", "grid_routes", "held_control_plan", "hermite_basis",
           "hermite_paths", "nearest_free", "optimised_offsets", "polyline_at",
           "rest_to_rest", "right_normals", "roundabout_offsets", "roundabout_paths",
           "route_cost", "route_states", "shortest_grid_paths", "slot_offsets", "smooth_route"]
