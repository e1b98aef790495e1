"""The four-agent default preset, ``fast-four_agents`` (issue #3).

It starts the network on the roundabout guess, which lies in the symmetric rotating
class, and trains under the "sum" penalty. These tests check that the preset is the
config the benchmark measured, that the guess is in that class (and the straight lines
are not), and that a short training run from it stays there.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scripts import load_script

from planners.guesses.paths import roundabout_paths
from planners.tsympocnet.presets import default_preset, preset
from planners.validation.symmetry import quarter_turn_symmetry, rotated_eps_scales
from tsymp_env.builtins import make_scenario

# The overrides of the measured rows (docs/reproduction.md).
MEASURED = {"warmup": False, "initial_guess": "roundabout", "penalty": "sum",
            "penalty_cutoff": 0.1}

rp = load_script("benchmarks/reproduce_paper.py")


def test_preset_is_the_measured_benchmark_config() -> None:
    args = rp.parse_args(["--parts", "four", "--scale", "0.5",
                          "--four-config", json.dumps(MEASURED),
                          "--four-key", "four_agents_roundabout_sum_scale_0.5"])
    assert rp.four_config(args) == preset("fast-four_agents")
    assert default_preset(make_scenario("four_agents")) == "fast-four_agents"
    # Every stage's l lies below the cut-off, so a plan whose pairs keep 0.1 apart
    # separates into four single-drone problems at the same eps.
    assert list(rotated_eps_scales(preset("fast-four_agents"))) == [1.0]


def _guess(amplitude: float) -> tuple[np.ndarray, np.ndarray]:
    s = make_scenario("four_agents")
    tau = np.linspace(0.0, 1.0, 201)
    return roundabout_paths(s.starts, s.goals, s.start_velocities, s.goal_velocities,
                            s.horizon, tau, amplitude)


def test_roundabout_guess_is_symmetric_rotating_and_the_straight_lines_are_not() -> None:
    w, v = _guess(0.25)
    got = quarter_turn_symmetry(w, v)
    assert got.symmetric_rotating and got.symmetry_error < 1e-12
    # The straight lines are quarter-turn symmetric too, but pass through the centre
    # (no turning sense): the criterion does not count them.
    w0, v0 = _guess(0.0)
    straight = quarter_turn_symmetry(w0, v0)
    assert straight.symmetry_error < 1e-12 and not straight.same_turning_sense


@pytest.mark.slow  # about 40 s: a real training run
@pytest.mark.slow_ci
@pytest.mark.usefixtures("jax_compile_cache")
def test_short_run_from_the_guess_stays_symmetric_and_clear() -> None:
    from planners.pipeline import plan_scenario

    config = preset("fast-four_agents").replace(adam_steps=150, lbfgs_steps=0)
    plan = plan_scenario(make_scenario("four_agents"), config=config, seed=3).plan
    got = quarter_turn_symmetry(plan.positions, plan.velocities)
    assert got.symmetric_rotating, got
    metrics = plan.meta.metrics
    assert metrics["min_pair_clearance"] > 0.1  # the pairs stay beyond the cut-off
    # no penetration of the circle and clear of the walls (seed 3 read +8e-3 and +2.4e-2)
    assert metrics["min_obstacle_clearance"] > 0
    assert metrics["min_wall_clearance"] > 0
