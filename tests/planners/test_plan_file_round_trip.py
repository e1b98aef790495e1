"""plan.npz from plan_scenario: round trip, the typed meta, version-1 files written by the
earlier writer, corrupt or mismatched files rejected."""

import dataclasses
import json

import numpy as np
import pytest

from planners.guesses.closed_form import cubic_plan
from planners.pipeline import TSympOCNetPlanner, plan_scenario
from planners.plan import METRIC_KEYS, PlanMeta, load_plan, save_plan
from planners.tsympocnet.config import TSympOCNetConfig
from planners.validation.shooting import validate_by_shooting
from tsymp_env.builtins import make_scenario

pytestmark = pytest.mark.usefixtures("jax_compile_cache")

TINY = TSympOCNetConfig(hidden=8, stages=2, adam_steps=20, lbfgs_steps=0, n_times=16,
                        latent_grid=101, chunk=10, eps0=1e-5, n1=0.5, n2=0.5)


@pytest.fixture(scope="module")
def result():
    return plan_scenario("room_swap", config=TINY, seed=3, margin=0.01, n_times=101)


def test_plan_contents_and_meta(result):
    plan = result.plan
    assert plan.times.shape == (101,) and plan.times[0] == 0 and plan.times[-1] == 10.0
    assert plan.positions.shape == plan.velocities.shape == plan.controls.shape == (101, 8, 2)
    assert plan.costates.shape == (101, 8, 4)
    meta = plan.meta
    assert isinstance(meta, PlanMeta)
    assert meta.format == "tsymp-plan" and meta.schema_version == 1
    assert meta.planner == "tsympocnet" and meta.margin == 0.01 and meta.seed == 3
    assert meta.config == TINY.to_dict() and meta.preset is None  # an explicit config
    assert meta.eps == pytest.approx(1e-5 * 0.5) and meta.l == pytest.approx(1e-3 * 0.5)
    assert meta.rounds is None  # an IPOPT field: not set by a network planner
    metrics = meta.metrics
    for key in ("cost", "cost_true", "cost_costate", "min_pair_clearance",
                "min_obstacle_clearance", "min_wall_clearance", "terminal_error",
                "hamiltonian_residual", "runtime_s", "iterations", "seed"):
        assert key in metrics
    assert metrics["iterations"] == 40 and "cost_control" not in metrics
    # the ends are exact by construction
    np.testing.assert_allclose(plan.positions[0], plan.scenario.starts, atol=1e-6)
    np.testing.assert_allclose(plan.positions[-1], plan.scenario.goals, atol=1e-6)
    assert metrics["terminal_error"] < 1e-6


def test_round_trip(result, tmp_path):
    path = tmp_path / "plan.npz"
    save_plan(result.plan, path)
    loaded = load_plan(path)
    for key in ("times", "positions", "velocities", "controls", "costates"):
        np.testing.assert_array_equal(getattr(loaded, key), getattr(result.plan, key))
    assert isinstance(loaded.meta, PlanMeta)
    assert loaded.meta.to_dict() == json.loads(json.dumps(result.plan.meta.to_dict()))
    assert loaded.meta == PlanMeta.from_dict(json.loads(json.dumps(result.plan.meta.to_dict())))
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {"times", "positions", "velocities", "controls", "costates",
                                   "meta"}
        stored = json.loads(str(data["meta"]))
    # The JSON layout of schema version 1: unset fields are left out, none is null.
    assert stored["format"] == "tsymp-plan" and stored["schema_version"] == 1
    assert "rounds" not in stored and "preset" not in stored and None not in stored.values()


def test_meta_is_frozen_and_validated(result):
    meta = result.plan.meta
    with pytest.raises(dataclasses.FrozenInstanceError):
        meta.planner = "pinn"
    assert meta.replace(preset="fast").preset == "fast" and meta.preset is None
    scenario = meta.scenario
    with pytest.raises(ValueError, match="`meta.format` must be 'tsymp-plan', got 'other'"):
        PlanMeta(scenario=scenario, format="other")
    with pytest.raises(ValueError, match="`meta.schema_version` must be 1, got 2"):
        PlanMeta(scenario=scenario, schema_version=2)
    with pytest.raises(ValueError, match="`meta.margin` must be a finite number >= 0"):
        PlanMeta(scenario=scenario, margin=-0.1)
    with pytest.raises(ValueError, match="`meta.eps` must be a finite number > 0"):
        PlanMeta(scenario=scenario, eps=0.0)
    with pytest.raises(TypeError, match="`meta.l` must be a number or None, got 'x'"):
        PlanMeta(scenario=scenario, l="x")
    with pytest.raises(ValueError, match="`meta.seed` must be an int >= 0 or None"):
        PlanMeta(scenario=scenario, seed=-1)
    with pytest.raises(TypeError, match="`meta.scenario` must be a dict"):
        PlanMeta(scenario="room_swap")
    with pytest.raises(TypeError, match="`meta.config` must be a dict or None, got list"):
        PlanMeta(scenario=scenario, config=[1])
    with pytest.raises(ValueError, match=r"unknown `meta` fields \['penalty'\]; allowed are"):
        PlanMeta.from_dict({**meta.to_dict(), "penalty": 1.0}, "test")
    with pytest.raises(ValueError, match="`meta.scenario` is missing"):
        PlanMeta.from_dict({"format": "tsymp-plan", "schema_version": 1}, "test")
    with pytest.raises(ValueError, match="`meta` must be a dict, got list"):
        PlanMeta.from_dict([], "test")
    assert set(meta.metrics) <= set(METRIC_KEYS)  # every name a planner writes is declared
    assert meta.metric("cost") == meta.metrics["cost"] and meta.metric("status") is None
    with pytest.raises(ValueError, match="unknown metric 'cots'; known are"):
        meta.metric("cots")


def _old_writer(path, arrays, meta):
    """What the version-1 writer did: the arrays and ``json.dumps(meta)`` of a plain dict."""
    np.savez(path, allow_pickle=False, meta=np.array(json.dumps(meta)), **arrays)


@pytest.mark.parametrize("planner", ["tsympocnet", "ipopt"])
def test_version_1_files_of_the_earlier_writer_load(tmp_path, planner):
    scenario = make_scenario("single_obstacle")
    cubic = cubic_plan(scenario, 51)
    arrays = {k: getattr(cubic, k) for k in ("times", "positions", "velocities", "controls",
                                              "costates")}
    metrics = {"cost": 0.5, "cost_true": 0.51, "min_pair_clearance": None, "runtime_s": 2.0,
               "iterations": 7}
    # The layouts the earlier writers produced, spelled out by hand.
    if planner == "tsympocnet":
        meta = {"format": "tsymp-plan", "schema_version": 1, "scenario": scenario.to_dict(),
                "planner": "tsympocnet", "config": TINY.to_dict(), "preset": None,
                "metrics": {**metrics, "seed": 4}, "margin": 0.0, "eps": 5e-6, "l": 5e-4,
                "seed": 4, "warmup_velocities": [[0.0, 0.1, -0.1, 0.0]] * 2}
    else:
        meta = {"format": "tsymp-plan", "schema_version": 1, "scenario": scenario.to_dict(),
                "planner": "ipopt", "config": {"n_intervals": 100, "margin": 0.01},
                "metrics": {**metrics, "status": "Solve_Succeeded", "converged": True},
                "margin": 0.01, "rounds": [{"iterations": 7, "status": "Solve_Succeeded",
                                            "constraints_added": 0, "lazy_constraints": 0}]}
    path = tmp_path / "v1.npz"
    _old_writer(path, arrays, meta)
    plan = load_plan(path)
    assert isinstance(plan.meta, PlanMeta) and plan.meta.planner == planner
    assert plan.meta.scenario == scenario.to_dict() and plan.scenario.name == "single_obstacle"
    assert plan.meta.metrics == meta["metrics"] and plan.meta.config == meta["config"]
    assert plan.margin == meta["margin"]
    np.testing.assert_array_equal(plan.positions, cubic.positions)
    if planner == "tsympocnet":
        assert (plan.meta.eps, plan.meta.l, plan.meta.seed) == (5e-6, 5e-4, 4)
        assert plan.meta.warmup_velocities == meta["warmup_velocities"]
        assert plan.meta.preset is None and plan.meta.rounds is None
    else:
        assert plan.meta.eps is None and plan.meta.l is None and plan.meta.seed is None
        assert plan.meta.rounds == meta["rounds"] and plan.meta.metric("converged") is True
        with pytest.raises(ValueError, match=r"`eps` was not given and the plan lacks it.*"
                                             r"planner 'ipopt'.*pass eps="):
            validate_by_shooting(plan)
    # Saved again, the file keeps the version-1 layout: the same JSON as the earlier writer.
    save_plan(plan, tmp_path / "again.npz")
    with np.load(tmp_path / "again.npz", allow_pickle=False) as data:
        again = json.loads(str(data["meta"]))
    assert again == {k: v for k, v in meta.items() if v is not None}


def test_shooting_validator_refuses_a_plan_without_a_penalty():
    plan = cubic_plan(make_scenario("single_obstacle"), 51)  # no penalty schedule
    assert plan.meta.eps is None and plan.meta.l is None
    with pytest.raises(ValueError, match=r"`eps` was not given and the plan lacks it: its meta "
                                         r"\(planner 'cubic'\) records no final penalty"):
        validate_by_shooting(plan)
    with pytest.raises(ValueError, match=r"`l` was not given and the plan lacks it"):
        validate_by_shooting(plan, eps=1e-4)


def test_corrupt_and_mismatched_files_rejected(result, tmp_path):
    good = tmp_path / "good.npz"
    save_plan(result.plan, good)
    raw = good.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="cannot read as .npz"):
        load_plan(tmp_path / "trunc.npz")
    arrays = dict(np.load(good, allow_pickle=False))
    cases = {
        "extra": ({**arrays, "junk": np.zeros(2)}, "keys must be"),
        "nan": ({**arrays, "positions": np.where(arrays["positions"] > 0, np.nan,
                                                 arrays["positions"])}, "non-finite"),
        "shape": ({**arrays, "controls": arrays["controls"][:, :4]}, "`controls` must have shape"),
        "format": ({**arrays, "meta": np.array(json.dumps(
            {**result.plan.meta.to_dict(), "format": "other"}))}, "format"),
        "version": ({**arrays, "meta": np.array(json.dumps(
            {**result.plan.meta.to_dict(), "schema_version": 2}))}, "schema_version"),
        "field": ({**arrays, "meta": np.array(json.dumps(
            {**result.plan.meta.to_dict(), "final_eps": 1e-5}))}, "unknown `meta` fields"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / f"{name}.npz"
        np.savez(path, allow_pickle=False, **content)
        with pytest.raises(ValueError, match=message):
            load_plan(path)


@pytest.mark.slow  # two more plans (about 40 s on 2 shared cores)
def test_planner_protocol_warm_start(result):
    planner = TSympOCNetPlanner(TINY.replace(stages=1), seed=1)
    scenario = result.plan.scenario
    short = scenario.replace(horizon=5.0)
    plan, warm = planner.plan(short, warm_start=result.params)
    assert plan.times[-1] == 5.0 and plan.meta.planner == "tsympocnet"
    plan2, _ = planner.plan(short, warm_start=warm)
    assert plan2.positions.shape == plan.positions.shape


def test_bad_arguments_rejected():
    with pytest.raises(ValueError, match="`method` must be one of"):
        plan_scenario("room_swap", method="sympnet")
    with pytest.raises(ValueError, match="`seed` must be"):
        plan_scenario("room_swap", seed=-1)
    with pytest.raises(ValueError, match="`n_times` must be"):
        plan_scenario("room_swap", n_times=2)
    with pytest.raises(ValueError, match="`resume=True` needs"):
        plan_scenario("room_swap", resume=True)
    with pytest.raises(ValueError, match="`preset` must be one of"):
        plan_scenario("room_swap", preset="nope")
    with pytest.raises(ValueError, match="`margin` must be >= 0"):
        TSympOCNetPlanner(margin=-1.0)
