"""plan.npz from plan_scenario: round trip, meta contents, corrupt or mismatched files rejected."""

import json

import numpy as np
import pytest

from planners.pipeline import TSympOCNetPlanner, plan_scenario
from planners.plan import load_plan, save_plan
from planners.tsympocnet.config import TSympOCNetConfig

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
    np.testing.assert_array_equal(plan.costates[..., 2:], plan.controls)  # u = B^T p
    meta = plan.meta
    assert meta["format"] == "tsymp-plan" and meta["schema_version"] == 1
    assert meta["planner"] == "tsympocnet" and meta["margin"] == 0.01 and meta["seed"] == 3
    assert meta["config"] == TINY.to_dict()
    assert meta["eps"] == pytest.approx(1e-5 * 0.5) and meta["l"] == pytest.approx(1e-3 * 0.5)
    metrics = meta["metrics"]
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
    assert loaded.meta == json.loads(json.dumps(result.plan.meta))
    with np.load(path, allow_pickle=False) as data:
        assert set(data.files) == {"times", "positions", "velocities", "controls", "costates",
                                   "meta"}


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
            {**result.plan.meta, "format": "other"}))}, "format"),
        "version": ({**arrays, "meta": np.array(json.dumps(
            {**result.plan.meta, "schema_version": 2}))}, "schema_version"),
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
    assert plan.times[-1] == 5.0 and plan.meta["planner"] == "tsympocnet"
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
