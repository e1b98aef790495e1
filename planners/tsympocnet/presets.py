"""The named presets of TSympOCNet and the default preset of a scenario.

- ``published-<scenario>``: the published hyper-parameters of ``ORIGINAL_CODE.md`` section 4.
- ``fast``: the default of ``tsymp plan`` for small room swaps.
- ``fast-maze``, ``fast-large``, ``fast-swarm3d``, ``fast-swarm3d-large``,
  ``fast-four_agents``: the defaults of the maze, of large swarms, of small scenarios whose
  straight lines boxes or spheres block, of large ones (the 3-D swarm) and of the
  four-agent crossing (`docs/planner.md`);
  ``fast-large-roundabout``: the previous default of large swarms (`docs/scale.md`).
"""

from __future__ import annotations

from planners.tsympocnet.config import TSympOCNetConfig
from tsymp_env.checks import check_choice
from tsymp_env.scenario import Scenario

__all__ = ["LARGE_SWARM", "PRESETS", "default_preset", "preset"]

_PUBLISHED_ROOM = TSympOCNetConfig()  # every default is the published room-swap setting

PRESETS: dict[str, TSympOCNetConfig] = {
    "published-room_swap": _PUBLISHED_ROOM,
    "published-single_obstacle": _PUBLISHED_ROOM.replace(
        activation="tanh", learning_rate=1e-3, eps0=1e-3, l0=1e-3, n1=0.8, n2=0.8),
    "published-four_agents": _PUBLISHED_ROOM.replace(
        activation="tanh", learning_rate=1e-3, eps0=1e-3, l0=1e-3, n1=0.8, n2=0.8, warmup=True),
    "published-maze": _PUBLISHED_ROOM.replace(
        n_modules=6, width=60, hidden=100, learning_rate=1e-3, eps0=1e-5, l0=1e-4,
        stages=50, adam_steps=300_000),
    "published-swarm3d": _PUBLISHED_ROOM.replace(
        n_modules=6, width=60, hidden=600, learning_rate=1e-3, eps0=1e-5, l0=1e-4,
        adam_steps=100_000, warmup=True),
    # Tuned on this machine (2 CPU cores) for room_swap M = 8 and 16; see docs/planner.md.
    # A stage ends once a chunk of 250 steps lowers the best loss by less than 30% with
    # no constraint violated (at most 3000 steps).
    "fast": _PUBLISHED_ROOM.replace(
        hidden=32, stages=2, adam_steps=3000, learning_rate=1e-2, eps0=1e-4, n1=0.1,
        lbfgs_steps=0, chunk=250, stop_rtol=0.3),
    # The maze (default of `tsymp plan --scenario maze`): starts from grid routes fitted
    # by the network, then eps 1e-3 -> 6e-5 at l = 1e-3; see docs/planner.md.
    "fast-maze": _PUBLISHED_ROOM.replace(
        hidden=32, stages=3, adam_steps=4000, learning_rate=3e-3, lr_decay=0.1, eps0=1e-3,
        n1=0.25, lbfgs_steps=0, chunk=500, initial_guess="routes"),
    # Many drones (default from LARGE_SWARM drones): the network (per-drone blocks of 4
    # rows) first fitted to the optimised bump guess, then 500 steps at eps 1e-5 of the
    # cut-off barrier summed over each drone's 8 nearest drones, and, only while a pair
    # still overlaps, up to two repair stages at eps 1e-4 and 1e-3 with a tenth of the
    # learning rate, each ending at its first clear evaluation (docs/scale.md).
    "fast-large": _PUBLISHED_ROOM.replace(
        hidden=32, stages=1, adam_steps=500, learning_rate=1e-2, eps0=1e-5,
        lbfgs_steps=0, chunk=50, penalty="sum", penalty_cutoff=0.02,
        initial_guess="optimised", guess_fit_steps=1500, drone_width=4, neighbours=8,
        repair_stages=2),
    # The previous default for many drones: full K, all pairs, the roundabout guess, 6000
    # steps at eps 1e-4 (room_swap M = 64: true cost 0.664 in 407 s, docs/scale.md).
    "fast-large-roundabout": _PUBLISHED_ROOM.replace(
        hidden=32, stages=2, adam_steps=3000, learning_rate=1e-2, eps0=1e-4, n1=1.0,
        lbfgs_steps=0, chunk=500, penalty="sum", penalty_cutoff=0.05,
        initial_guess="roundabout"),
    # The 3-D swarm (default of `tsymp plan --scenario swarm3d`): the network first fitted
    # to the prioritised slot guess (states and costates), then a gentler, decaying Adam;
    # from the roundabout, fast-large drives drones through the boxes (docs/planner.md).
    "fast-swarm3d": _PUBLISHED_ROOM.replace(
        hidden=32, stages=2, adam_steps=1500, learning_rate=3e-3, lr_decay=0.1, eps0=1e-4,
        n1=1.0, lbfgs_steps=0, chunk=500, penalty="sum", penalty_cutoff=0.05,
        initial_guess="slots"),
}
# Many drones where obstacles block the straight lines (default of the 3-D swarm): the
# slot guess improved by the optimised bump guess (penalty from weight 1e3, kept clear),
# the network in per-drone blocks of 4 rows, the barrier over each drone's 8 nearest
# drones; one stage of fast-swarm3d's decaying Adam, then repair stages while anything
# overlaps (as fast-large). docs/scale.md has the swarm3d numbers.
PRESETS["fast-swarm3d-large"] = PRESETS["fast-swarm3d"].replace(
    stages=1, adam_steps=500, chunk=50, repair_stages=2, initial_guess="optimised",
    guess_fit_steps=1500, drone_width=4, neighbours=8)
# Four drones round the circle (default of `tsymp plan --scenario four_agents`): the
# published four-agent hyper-parameters at half the steps, started from the roundabout
# guess (the rotating class) instead of the warm-up, with the "sum" penalty, under which
# the symmetric plan separates into four rotated single-drone problems; measured 5 of 5
# seeds symmetric with the shooting validator agreeing (docs/reproduction.md).
PRESETS["fast-four_agents"] = PRESETS["published-four_agents"].scaled(0.5).replace(
    warmup=False, initial_guess="roundabout", penalty="sum", penalty_cutoff=0.1)

LARGE_SWARM = 64  # drones from which `default_preset` is "fast-large"
def preset(name: str) -> TSympOCNetConfig:
    """The named preset (see :data:`PRESETS`)."""
    check_choice("preset", name, sorted(PRESETS))
    return PRESETS[name]


def default_preset(scenario: Scenario) -> str:
    """The preset ``tsymp plan`` (and ``plan_scenario``) uses without a preset or config.

    Chosen from what the scenario contains, never from its name
    (:func:`planners.selection.choose_preset`), so a renamed copy of a built-in gets the
    built-in's preset: "fast-maze" where walls or boxes block the straight lines of a 2-D
    room (from the straight-line start its paths end up through the walls),
    "fast-swarm3d" where boxes block them elsewhere (from the roundabout, drones fly
    through the boxes), "fast-swarm3d-large" there from :data:`LARGE_SWARM` drones (the
    3-D swarm), "fast-large" for :data:`LARGE_SWARM` drones or more (from the
    straight lines the room swap jams head-on in the middle and the published max penalty
    pushes one pair per time sample), "fast-four_agents" for drones swapping round a
    circle (from the straight lines most seeds end in an asymmetric local optimum),
    "fast" for everything else (``planners.pipeline.DEFAULT_PRESET``). The measurements
    behind each are in ``docs/planner.md``.

    Raises:
        TypeError: If `scenario` is not a Scenario.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"`scenario` must be a Scenario, got {type(scenario).__name__}")
    from planners.selection import choose_preset  # it imports LARGE_SWARM from here

    return choose_preset(scenario)[0]
