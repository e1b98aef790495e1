"""The planner registry: every entry is made by name, bad names and options are refused,
and the command line, the pipeline, the re-planners and the scale benchmark read one list."""

import dataclasses

import numpy as np
import pytest
from needs import needs_extra
from plan_helpers import CubicPlanner
from scripts import load_script

from planners import registry
from planners.auto import AutoPlanner
from planners.cli import build_parser
from planners.pipeline import METHODS, TSympOCNetPlanner
from planners.plan import Plan
from planners.policies.replanners import REPLANNERS
from planners.registry import (
    PLANNERS,
    PlannerSpec,
    TSympOCNetOptions,
    make_planner,
    option_names,
)
from planners.tsympocnet.presets import preset
from tsymp_env.builtins import make_scenario

OPTIONS = {"auto": {"seed": 1, "margin": 0.004, "time_limit": 60.0, "steps_scale": 0.1,
                    "ipopt": False},
           "tsympocnet": {"preset": "fast-maze", "seed": 3, "margin": 0.01, "n_times": 51},
           "pinn": {"config": preset("fast").scaled(0.1), "seed": 2},
           "ipopt": {"n_intervals": 20, "margin": 0.01, "time_limit": 30.0, "guess": "slots"}}


def _fields(options):
    return {f.name: getattr(options, f.name) for f in dataclasses.fields(options)}


def _options_of(planner):
    if isinstance(planner, TSympOCNetPlanner | AutoPlanner):
        return planner.options
    return planner.config


def test_options_cover_every_entry():
    assert set(OPTIONS) == set(PLANNERS)


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_every_entry_round_trips_through_make_planner(name):
    if PLANNERS[name].extra:
        needs_extra("casadi", "ipopt")
    planner = make_planner(name, **OPTIONS[name])
    options = _options_of(planner)
    assert isinstance(options, PLANNERS[name].options())
    for key, value in OPTIONS[name].items():
        assert getattr(options, key) == value, key
    assert set(option_names(name)) == set(_fields(options))
    # All of an options object's fields make the same planner again.
    again = make_planner(name, **_fields(options))
    assert _options_of(again) == options and type(again) is type(planner)
    assert callable(planner.plan)
    if isinstance(planner, TSympOCNetPlanner):
        assert planner.method == name


def test_defaults_are_the_options_types_defaults():
    planner = make_planner("tsympocnet")
    assert planner.options == TSympOCNetOptions() and planner.config is None


def test_unknown_names_and_options_are_refused():
    with pytest.raises(ValueError, match=r"unknown planner 'rrt'; registered are "
                                         r"\['auto', 'tsympocnet', 'pinn', 'ipopt'\]"):
        make_planner("rrt")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['stepz'\] for planner "
                                         r"'tsympocnet'; allowed are \['config', 'preset'"):
        make_planner("tsympocnet", stepz=3)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['preset'\] for planner "
                                         r"'ipopt'; allowed are \['n_intervals'"):
        make_planner("ipopt", preset="fast")
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['steps'\] for planner 'pinn'"):
        TSympOCNetPlanner(method="pinn", steps=3)
    with pytest.raises(ValueError, match="`method` must be one of"):
        TSympOCNetPlanner(method="ipopt")


@pytest.mark.parametrize("name, options, error, match", [
    ("tsympocnet", {"seed": -1}, ValueError, "`seed` must be an int >= 0, got -1"),
    ("tsympocnet", {"seed": True}, ValueError, "`seed` must be an int >= 0, got True"),
    ("tsympocnet", {"margin": -0.1}, ValueError, "`margin` must be >= 0 and finite, got -0.1"),
    ("tsympocnet", {"margin": float("inf")}, ValueError, "`margin` must be >= 0 and finite"),
    ("tsympocnet", {"n_times": 2}, ValueError, "`n_times` must be an int >= 3, got 2"),
    ("tsympocnet", {"preset": "nope"}, ValueError, "`preset` must be one of"),
    ("tsympocnet", {"resume": True}, ValueError, "`resume=True` needs a `checkpoint_dir`"),
    ("pinn", {"config": {"hidden": 8}}, TypeError, "`config` must be a TSympOCNetConfig, got dict"),
    ("ipopt", {"n_intervals": 0}, ValueError, "`n_intervals` must be an int >= 1, got 0"),
    ("ipopt", {"guess": "straight"}, ValueError, "`guess` must be one of"),
    ("ipopt", {"time_limit": -1.0}, ValueError, "`time_limit` must be > 0 seconds or None"),
])
def test_bad_option_values_are_refused(name, options, error, match):
    with pytest.raises(error, match=match):
        make_planner(name, **options)


def test_the_cli_offers_exactly_the_registry():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    method = next(a for a in sub.choices["plan"]._actions if a.dest == "method")
    assert list(method.choices) == sorted(PLANNERS) and "ipopt" in method.choices


def test_pipeline_replanners_and_benchmark_read_the_registry():
    assert set(METHODS) == {n for n, s in PLANNERS.items() if s.model is not None}
    assert set(METHODS) == {"tsympocnet", "pinn"}
    assert set(REPLANNERS) <= set(PLANNERS) and set(REPLANNERS) == {"tsympocnet", "ipopt"}
    scale = load_script("benchmarks/scale.py")
    assert set(scale.METHODS) == set(PLANNERS) | set(scale.VARIANTS)
    assert scale.METHODS[:2] == ("ipopt", "ipopt-slots")  # the table's order is kept
    assert all(base in PLANNERS for base, _ in scale.VARIANTS.values())


def test_scale_variant_is_an_option_of_the_ipopt_entry():
    needs_extra("casadi", "ipopt")
    scale = load_script("benchmarks/scale.py")
    planner = scale.planner_of("ipopt-slots", 2, 60.0, None)
    assert (planner.config.guess, planner.config.seed, planner.config.time_limit) == (
        "slots", 2, 60.0)
    assert scale.planner_of("ipopt", 0, 60.0, None).config.guess == "auto"
    network = scale.planner_of("pinn", 1, 60.0, "fast")
    assert (network.method, network.options.preset, network.options.seed) == ("pinn", "fast", 1)


def test_scale_set_overrides_the_preset_and_keys_the_row():
    scale = load_script("benchmarks/scale.py")
    overrides = scale.parse_overrides('{"drone_width": 4}', 8)
    assert overrides == {"drone_width": 4, "neighbours": 8}
    scenario = scale.make("room_swap_64")
    config = scale.planner_of("tsympocnet", 0, 60.0, None, overrides, scenario).options.config
    assert (config.drone_width, config.neighbours, config.initial_guess) == (4, 8, "optimised")
    config = scale.planner_of("tsympocnet", 0, 60.0, "fast-large-roundabout", {"neighbours": 16},
                              scenario).options.config
    assert (config.drone_width, config.neighbours, config.initial_guess) == (
        None, 16, "roundabout")
    row = {"method": "tsympocnet", "scenario": "room_swap_64", "seed": 0}
    old = {**row, "neighbours": 8}  # a row from before --set keys like --neighbours 8
    assert scale._key(old) == scale._key({**row, "overrides": {"neighbours": 8}})
    assert scale._key(old) != scale._key({**row, "overrides": overrides})
    assert scale._key({**old, "preset": "fast-large"}) != scale._key(
        {**old, "preset": "fast-large-roundabout"})  # another preset is another row
    assert scale._suffix(overrides) == "_drone_width4_k8"
    for bad, match in (('{"drone_wdth": 4}', "unknown config key"), ("[4]", "JSON object"),
                       ('{"drone_width": 0}', "drone_width"), ("{4", "JSON object")):
        with pytest.raises(SystemExit, match=match):
            scale.parse_overrides(bad, None)


def test_a_new_entry_is_one_change(monkeypatch):
    """An entry added to PLANNERS is made by name and offered by the command line."""

    @dataclasses.dataclass(frozen=True, kw_only=True)
    class CubicOptions:
        n_points: int = 401

    spec = PlannerSpec(summary="cubic Hermite paths (collision-blind)", label="cubic",
                       options=lambda: CubicOptions,
                       build=lambda o: CubicPlanner(o.n_points))
    monkeypatch.setitem(registry.PLANNERS, "cubic", spec)
    planner = make_planner("cubic", n_points=11)
    plan, warm = planner.plan(make_scenario("single_obstacle"))
    assert isinstance(plan, Plan) and plan.times.shape == (11,) and warm == 1
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['seed'\] for planner 'cubic'"):
        make_planner("cubic", seed=1)
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    method = next(a for a in sub.choices["plan"]._actions if a.dest == "method")
    assert "cubic" in method.choices


@pytest.mark.usefixtures("jax_compile_cache")
@pytest.mark.parametrize("name", [
    pytest.param("tsympocnet", marks=pytest.mark.slow),  # a training compile, about 30 s
    "ipopt"])
def test_each_kind_of_entry_plans(name):
    """A network entry and the IPOPT entry each return a plan of their own method."""
    if PLANNERS[name].extra:
        needs_extra("casadi", "ipopt")
    options = ({"n_intervals": 20, "time_limit": 60.0} if name == "ipopt" else
               {"config": preset("fast").replace(stages=1, adam_steps=20, lbfgs_steps=0,
                                                 warmup=False, hidden=8, n_times=16,
                                                 latent_grid=101, chunk=10),
                "n_times": 51, "seed": 1})
    scenario = make_scenario("single_obstacle")
    plan, warm = make_planner(name, **options).plan(scenario)
    assert plan.meta.planner == name and plan.meta.scenario == scenario.to_dict()
    assert plan.times[-1] == pytest.approx(scenario.horizon)
    np.testing.assert_allclose(plan.positions[0], scenario.starts, atol=1e-5)
    assert warm is not None


@pytest.mark.parametrize("planner, names", [
    ("tsympocnet", ["TSympOCNet replay", "TSympOCNet tracking"]),
    ("pinn", ["PINN tracking"]),  # not replayable: its controls need not fly its positions
    ("ipopt", ["IPOPT replay", "IPOPT tracking"]),
    ("cubic", ["cubic replay", "cubic tracking"])])  # not registered: its own name
def test_the_comparison_labels_plans_from_the_registry(tmp_path, planner, names):
    from planners.evaluation.compare import _plan_policies
    from planners.guesses.closed_form import cubic_plan
    from planners.plan import save_plan

    plan = cubic_plan(make_scenario("single_obstacle"), 101)
    save_plan(plan._replace(meta=plan.meta.replace(planner=planner)), tmp_path / "plan.npz")
    assert [name for name, *_ in _plan_policies(str(tmp_path))] == names
