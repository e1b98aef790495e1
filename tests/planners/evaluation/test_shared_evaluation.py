"""Evaluation: the shared metrics on flown trajectories, both views, SB3 models, the CLI."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from needs import needs_extra
from plan_helpers import cubic_plan, parallel_lanes

from planners.cli import main
from planners.evaluation.rollout import EvaluationConfig, aggregate, evaluate_policy, rollout
from planners.plan import save_plan
from planners.policies.replay import PlanReplayPolicy
from planners.policies.tracking import PlanTrackingPolicy
from tsymp_env.env import DroneSwarmEnv
from tsymp_env.metrics import trajectory_metrics
from tsymp_env.scenario import Scenario

NOISY = {"action_noise": 0.02, "wind": (0.01, -0.005)}


def _no_timing(records):
    return [{k: v for k, v in r.items() if "seconds" not in k} for r in records]


def test_report_scores_every_episode_with_the_shared_metrics():
    scenario = parallel_lanes(3)
    policy = PlanTrackingPolicy(cubic_plan(scenario, 501))
    config = EvaluationConfig(episodes=3, seed=5, **NOISY)
    report = evaluate_policy(policy, scenario, config)
    episodes, agg = report["episodes"], report["aggregate"]
    assert [e["seed"] for e in episodes] == [5, 6, 7]
    for key in ("cost", "cost_control", "running_cost", "collision_steps", "min_clearance",
                "terminal_error", "terminal_velocity_error", "success",
                "policy_seconds_per_step", "env_seconds_per_step"):
        assert key in episodes[0] and key in agg
    values = [e["terminal_error"] for e in episodes]
    assert agg["terminal_error"]["mean"] == pytest.approx(np.mean(values))
    assert agg["terminal_error"]["std"] == pytest.approx(np.std(values))
    assert agg["success_rate"] == 1.0 and agg["collision_steps_total"] == 0
    # the commanded-control cost is the environment's running cost (ZOH) to O(dt)
    assert episodes[0]["cost_control"] == pytest.approx(episodes[0]["running_cost"], rel=1e-2)
    again = evaluate_policy(policy, scenario, config)
    assert _no_timing(again["episodes"]) == _no_timing(episodes)  # seeded, deterministic


def test_metrics_are_those_of_the_flown_trajectory():
    scenario = parallel_lanes(2)
    env = DroneSwarmEnv(scenario, **{**NOISY, "wind": list(NOISY["wind"])})
    flown = rollout(PlanReplayPolicy(cubic_plan(scenario, 501), env), env, seed=0)
    assert flown.positions.shape == (201, 2, 2) and flown.times[-1] == pytest.approx(10.0)
    expected = trajectory_metrics(scenario, flown.times, flown.positions, flown.velocities,
                                  flown.controls)
    report = evaluate_policy(PlanReplayPolicy(cubic_plan(scenario, 501)), scenario,
                             EvaluationConfig(episodes=1, **NOISY))
    for key, value in expected.items():
        assert report["episodes"][0][key] == pytest.approx(value)
    assert report["episodes"][0]["success"] is False  # wind blows replay off its goals


def test_collisions_are_counted_against_the_true_radius():
    # Lanes 0.045 apart: a 0.02 drone pair clears by 0.005, a margin-inflated 0.025 pair
    # would overlap. The plan carries the margin; the evaluation uses the true radius.
    room = [[-0.545, 0.545], [-0.545, 0.545]]
    kwargs = {"name": "close_lanes", "dim": 2, "horizon": 10.0, "room": room,
              "starts": [[-0.4, 0.0], [-0.4, 0.045]], "goals": [[0.4, 0.0], [0.4, 0.045]]}
    true = Scenario(radius=0.02, **kwargs)
    plan = cubic_plan(true, 501, margin=0.005)
    report = evaluate_policy(PlanTrackingPolicy(plan), true, EvaluationConfig(episodes=1))
    assert report["episodes"][0]["collision_steps"] == 0
    assert report["episodes"][0]["min_pair_clearance"] == pytest.approx(0.005, abs=1e-5)
    # head-on swap on one line: collides, so no success however close to the goals
    swap = Scenario(radius=0.02, **{**kwargs, "starts": [[-0.4, 0.0], [0.4, 0.0]],
                                    "goals": [[0.4, 0.0], [-0.4, 0.0]]})
    report = evaluate_policy(PlanTrackingPolicy(cubic_plan(swap, 501)), swap,
                             EvaluationConfig(episodes=1))
    episode = report["episodes"][0]
    assert episode["collision_steps"] > 0 and episode["min_pair_clearance"] < 0
    assert episode["terminal_error"] < 1e-3 and episode["success"] is False
    assert report["aggregate"]["episodes_with_collision"] == 1


def test_gym_view_with_predict_scores_the_same_as_the_parallel_view():
    scenario = parallel_lanes(3)
    policy = PlanTrackingPolicy(cubic_plan(scenario, 501))
    runs = {view: evaluate_policy(policy, scenario,
                                  EvaluationConfig(episodes=2, view=view, start_jitter=0.01,
                                                   **NOISY))
            for view in ("parallel", "gym")}
    for a, b in zip(*(_no_timing(r["episodes"]) for r in runs.values())):
        for key, value in a.items():
            assert b[key] == (value if value is None or isinstance(value, bool)
                              else pytest.approx(value, rel=1e-6, abs=1e-9)), key


def test_an_sb3_model_evaluates_through_the_same_code():
    sb3 = needs_extra("stable_baselines3", "rl")
    from tsymp_env.gym_env import DroneSwarmGymEnv

    scenario = parallel_lanes(2)
    model = sb3.PPO("MlpPolicy", DroneSwarmGymEnv(scenario), n_steps=64, seed=0, device="cpu")
    report = evaluate_policy(model, scenario, EvaluationConfig(episodes=2, view="gym"))
    assert len(report["episodes"]) == 2
    assert np.isfinite(report["aggregate"]["cost_control"]["mean"])
    # the same flight by hand: the model's joint action times max_acceleration, in the
    # environment the evaluation builds (seed 0, dt T / 200)
    env = DroneSwarmEnv(scenario)
    obs, _ = env.reset(seed=0)
    while env.agents:
        joint = np.concatenate([obs[a] for a in env.possible_agents])
        a = np.clip(model.predict(joint, deterministic=True)[0], -1, 1).reshape(2, 2)
        obs = env.step({n: a[i] * scenario.max_acceleration
                        for i, n in enumerate(env.possible_agents)})[0]
    final = np.linalg.norm(env.positions - scenario.goals, axis=-1).max()
    assert report["episodes"][0]["terminal_error"] == pytest.approx(final, rel=1e-5)


def test_a_predict_only_object_works_and_views_check_the_policy():
    class Zero:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros(4, np.float32), state

    scenario = parallel_lanes(2)
    report = evaluate_policy(Zero(), scenario, EvaluationConfig(episodes=1, view="gym"))
    assert report["episodes"][0]["terminal_error"] == pytest.approx(0.8)
    env = DroneSwarmEnv(scenario)
    with pytest.raises(TypeError, match="must be callable on the observation dict"):
        rollout(Zero(), env, seed=0)
    with pytest.raises(TypeError, match="needs predict"):
        rollout(lambda obs: obs, env, seed=0, view="gym")
    with pytest.raises(ValueError, match="`view` must be one of"):
        rollout(Zero(), env, seed=0, view="aec")


def test_a_mismatched_plan_is_refused_before_flying():
    plan = cubic_plan(parallel_lanes(2), 101)
    with pytest.raises(ValueError, match="number of agents"):
        evaluate_policy(PlanTrackingPolicy(plan), parallel_lanes(3), EvaluationConfig(episodes=1))


@pytest.mark.parametrize("kwargs, match", [
    ({"episodes": 0}, "`episodes` must be an int >= 1"),
    ({"seed": -1}, "`seed` must be an int >= 0"),
    ({"action_noise": -0.1}, "`action_noise` must be a finite number >= 0"),
    ({"start_jitter": float("inf")}, "`start_jitter` must be a finite number >= 0"),
    ({"goal_tolerance": 0.0}, "`goal_tolerance` must be a number > 0"),
    ({"view": "aec"}, "`view` must be one of"),
    ({"wind": (float("nan"), 0.0)}, "`wind` must be a finite vector"),
])
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EvaluationConfig(**kwargs)


def test_aggregate_skips_missing_values():
    agg = aggregate([{"success": True, "collision_steps": 0, "x": None, "y": 1.0},
                     {"success": False, "collision_steps": 2, "x": None, "y": 3.0}])
    assert "x" not in agg and agg["y"]["mean"] == 2.0 and agg["success_rate"] == 0.5
    assert agg["collision_steps_total"] == 2 and agg["episodes_with_collision"] == 1


@pytest.fixture
def plan_dir(tmp_path):
    save_plan(cubic_plan(parallel_lanes(2), 501), tmp_path / "plan.npz")
    return tmp_path


def test_cli_evaluate_writes_evaluation_json_and_a_gif(plan_dir, tmp_path, capsys):
    out = tmp_path / "eval"
    rc = main(["evaluate", "--plan", str(plan_dir), "--policy", "track", "--episodes", "2",
               "--action-noise", "0.02", "--wind", "0.01,-0.005", "--start-jitter", "0.005",
               "--seed", "3", "--out", str(out), "--gif", str(out / "run.gif")])
    assert rc == 0
    report = json.loads((out / "evaluation.json").read_text())
    assert report["policy"] == "track" and len(report["episodes"]) == 2
    assert report["config"]["wind"] == [0.01, -0.005] and report["episodes"][0]["seed"] == 3
    assert report["aggregate"]["success_rate"] == 1.0
    assert os.path.getsize(out / "run.gif") > 0  # its folder is created
    assert "success rate" in capsys.readouterr().out


def test_compare_tracks_the_position_spline_beside_the_plan_when_asked(tmp_path):
    """A plan whose velocities are not the rate of its positions: its "tracking" row follows
    those velocities off the checked path, its "tracking (spline)" row flies the positions
    (terminal error 100 x smaller), and the CLI records which reference it flew."""
    from planners.evaluation.compare import compare_methods

    scenario = parallel_lanes(3, drag=0.3)
    plan = cubic_plan(scenario, 1001)
    wrong = plan._replace(velocities=plan.velocities
                          * (1 + 0.3 * np.sin(plan.times))[:, None, None])
    save_plan(wrong, tmp_path / "plan.npz")
    rows = compare_methods(scenario, plans=[str(tmp_path)], references=("plan", "spline"),
                           config=EvaluationConfig(episodes=1))
    by_name = {r["method"]: r for r in rows}
    assert list(by_name) == ["cubic replay", "cubic tracking", "cubic tracking (spline)"]
    assert (100 * by_name["cubic tracking (spline)"]["terminal_error"]
            < by_name["cubic tracking"]["terminal_error"]), rows
    with pytest.raises(ValueError, match=r"references must be a non-empty list of \['plan', "
                                         r"'spline'\], got \['positions'\]"):
        compare_methods(scenario, plans=[str(tmp_path)], references=("positions",))
    assert main(["evaluate", "--plan", str(tmp_path), "--reference", "spline", "--episodes",
                 "1", "--out", str(tmp_path / "eval")]) == 0
    report = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    assert report["reference"] == "spline"
    spline_error = by_name["cubic tracking (spline)"]["terminal_error"]
    assert report["aggregate"]["terminal_error"]["mean"] == pytest.approx(spline_error)


def test_cli_evaluate_replay_defaults_to_the_plan_directory(plan_dir):
    assert main(["evaluate", "--plan", str(plan_dir / "plan.npz"), "--policy", "replay",
                 "--episodes", "1"]) == 0
    assert (plan_dir / "evaluation.json").exists()


def test_cli_evaluate_errors(plan_dir, tmp_path, capsys):
    assert main(["evaluate", "--plan", str(tmp_path / "none"), "--episodes", "1"]) == 2
    assert "no plan file" in capsys.readouterr().err
    assert main(["evaluate", "--plan", str(plan_dir), "--wind", "0.1,0,0"]) == 2
    assert "--wind must have 2 components" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--plan", str(plan_dir), "--wind", "east"])
    assert "--wind must be comma-separated numbers" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--plan", str(plan_dir), "--policy", "dance"])
