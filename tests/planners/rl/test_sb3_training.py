"""SB3 adapters, training, loading, evaluation and the comparison table (extra `rl`)."""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest
from needs import needs_extra

needs_extra("stable_baselines3", "rl")

from stable_baselines3.common.env_checker import check_env  # noqa: E402

from planners.evaluation.rollout import EvaluationConfig, evaluate_policy  # noqa: E402
from planners.rl.curve import read_monitor  # noqa: E402
from planners.rl.envs import HorizonTerminal, SharedSwarmVecEnv, make_central_vec_env  # noqa: E402
from planners.rl.policy import load_policy  # noqa: E402
from planners.rl.train import RLConfig, train_rl  # noqa: E402
from tsymp_env.builtins import make_scenario  # noqa: E402
from tsymp_env.env import DroneSwarmEnv  # noqa: E402
from tsymp_env.gym_env import DroneSwarmGymEnv  # noqa: E402

# A tiny but real PPO run: 4 copies x 128 steps per rollout, 4 rollouts.
SMOKE = RLConfig(n_copies=4, ppo_n_steps=128, ppo_batch_size=256, ppo_epochs=2)


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("ppo"))
    run = train_rl("single_obstacle", algo="ppo", timesteps=2048, seed=3, out_dir=out,
                   config=SMOKE, progress=False)
    return out, run


# ------------------------------------------------------------------ adapters
@pytest.mark.parametrize("name", ["single_obstacle", "four_agents"])
def test_central_view_adapter_passes_sb3_check_env_without_warnings(name):
    env = HorizonTerminal(DroneSwarmGymEnv(name, dt=0.2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, warn=True)


def test_horizon_terminal_ends_at_the_horizon_as_termination():
    env = HorizonTerminal(DroneSwarmGymEnv("single_obstacle", dt=1.0))
    env.reset(seed=0)
    for k in range(10):
        _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert truncated is False and terminated is (k == 9)
    assert info["final_goal_distance"] == pytest.approx(np.sqrt(2.0), rel=1e-6)
    assert info["collision_steps"] == 0


@pytest.mark.parametrize("seed, events", [(0, False), (7, False), (3, True)])
def test_shared_vec_env_reproduces_the_pettingzoo_env_step_for_step(seed, events):
    """One copy of the batched adapter, with jitter and noise (and random pop-up obstacles
    and goal changes), equals DroneSwarmEnv."""
    kwargs = {"dt": 0.5, "start_jitter": 0.01, "action_noise": 0.05}
    if events:
        kwargs.update(random_obstacles=2, random_goal_changes=2, random_event_window=(0, 1))
    scenario = make_scenario("four_agents", max_acceleration=2.5)  # slot action = u / 2.5
    venv = SharedSwarmVecEnv(scenario, n_copies=1, **kwargs)
    env = DroneSwarmEnv(scenario, **kwargs)
    venv.seed(seed)
    obs = venv.reset()
    ref, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    agents = env.possible_agents
    np.testing.assert_allclose(obs, np.stack([ref[a] for a in agents]), atol=1e-6)
    for k in range(env.max_steps):
        action = rng.uniform(-1.2, 1.2, (4, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(action)
        ref, ref_rewards, _, _, ref_infos = env.step(
            {a: 2.5 * np.clip(action[i], -1, 1) for i, a in enumerate(agents)})
        np.testing.assert_allclose(rewards, [ref_rewards[a] for a in agents], rtol=1e-5,
                                   atol=1e-6)
        last = k == env.max_steps - 1
        assert dones.tolist() == [last] * 4
        got = np.stack([i["terminal_observation"] for i in infos]) if last else obs
        np.testing.assert_allclose(got, np.stack([ref[a] for a in agents]), atol=1e-5)
        for j, space in enumerate([venv.observation_space] * 4):
            assert space.contains(got[j])
    assert all(i["TimeLimit.truncated"] is False for i in infos)
    np.testing.assert_allclose([i["final_goal_distance"] for i in infos],
                               [ref_infos[a]["goal_distance"] for a in agents], rtol=1e-5)
    # auto-reset: the returned observation is a fresh episode's first one
    assert np.all(obs[:, 6] == 1.0)  # time remaining / T


def test_shared_vec_env_is_deterministic_for_equal_seeds():
    def episode(seed):
        venv = SharedSwarmVecEnv("single_obstacle", n_copies=3, dt=1.0, start_jitter=0.02,
                                 action_noise=0.1)
        venv.seed(seed)
        out = [venv.reset()]
        for _ in range(10):
            out.append(venv.step(np.full((3, 2), 0.3, np.float32))[0])
        return np.array(out)

    np.testing.assert_array_equal(episode(5), episode(5))
    assert not np.array_equal(episode(5), episode(6))


def test_supersuit_recipe_runs_on_the_env_but_cannot_be_seeded_by_ppo():
    """The verified SuperSuit path (why the project uses its own adapter)."""
    ss = needs_extra("supersuit", "rl")
    from stable_baselines3 import PPO

    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(
        DroneSwarmEnv("four_agents", dt=2.0)), 2, num_cpus=0, base_class="stable_baselines3")
    assert venv.num_envs == 8
    venv.reset()
    for _ in range(5):
        _, _, dones, infos = venv.step(np.zeros((8, 2), np.float32))
    assert dones.all() and "terminal_observation" in infos[0]
    with pytest.raises(AttributeError, match="seed"):
        PPO("MlpPolicy", venv, seed=0, n_steps=8, batch_size=8)


def test_central_vec_env_has_joint_spaces():
    venv = make_central_vec_env(make_scenario("four_agents"), 2, dt=1.0)
    assert venv.observation_space.shape == (4 * 26,) and venv.action_space.shape == (8,)
    assert venv.reset().shape == (2, 104)


@pytest.mark.parametrize("kwargs, match", [
    ({"n_copies": 0}, "n_copies"),
    ({"on_collision": "terminate"}, "on_collision"),
    ({"render_mode": "rgb_array"}, "does not render"),
])
def test_shared_vec_env_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SharedSwarmVecEnv("single_obstacle", **kwargs)


def test_shared_vec_env_bad_actions_and_order_raise():
    venv = SharedSwarmVecEnv("single_obstacle", n_copies=2)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((2, 2)))
    venv.reset()
    with pytest.raises(ValueError, match="finite of shape"):
        venv.step(np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match="finite of shape"):
        venv.step(np.zeros((3, 2)))


# ------------------------------------------------------------------ training
def test_ppo_smoke_run_trains_saves_loads_and_evaluates(ppo_run):
    out, run = ppo_run
    for name in ("model.zip", "vecnormalize.pkl", "run.json", "scenario.json", "monitor.csv",
                 "training_curve.png"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    assert run["seed"] == 3 and run["segments"][0]["seed"] == 3
    assert run["total_timesteps"] >= 2048 and run["env_kwargs"]["terminal_position_weight"] == 100
    monitor = read_monitor(os.path.join(out, "monitor.csv"))
    assert monitor["r"].size >= 2048 // 50 and np.all(monitor["l"] == 50)
    policy = load_policy(out)
    report = evaluate_policy(policy, policy.scenario, EvaluationConfig(episodes=2, view="gym"))
    episodes = report["episodes"]
    assert len(episodes) == 2 and episodes[0]["reached_time"] == pytest.approx(10.0)
    assert episodes[0]["terminal_error"] == episodes[1]["terminal_error"]  # deterministic


def test_loaded_policy_is_deterministic_and_its_two_conventions_agree(ppo_run):
    out, _ = ppo_run
    a, b = load_policy(out), load_policy(out)
    env = DroneSwarmEnv("single_obstacle")
    obs, _ = env.reset(seed=0)
    joint = obs["drone_0"]
    np.testing.assert_array_equal(a.predict(joint)[0], b.predict(joint)[0])
    assert a.predict(joint)[0].shape == (2,) and a.predict(joint[None])[0].shape == (1, 2)
    np.testing.assert_allclose(a(obs)["drone_0"], np.clip(a.predict(joint)[0], -1, 1))
    with pytest.raises(ValueError, match="joint observation of shape"):
        a.predict(np.zeros(5))


def test_resume_continues_the_run_with_the_next_seed(ppo_run, tmp_path):
    import shutil

    out = str(tmp_path / "run")
    shutil.copytree(ppo_run[0], out)
    rows = read_monitor(os.path.join(out, "monitor.csv"))["r"].size
    run = train_rl("single_obstacle", algo="ppo", timesteps=512, out_dir=out, resume=True,
                   progress=False)
    assert [s["seed"] for s in run["segments"]] == [3, 4]
    assert run["total_timesteps"] >= ppo_run[1]["total_timesteps"] + 512
    assert read_monitor(os.path.join(out, "monitor.csv"))["r"].size > rows  # appended
    with pytest.raises(ValueError, match="algo 'ppo'"):
        train_rl("single_obstacle", algo="sac", timesteps=10, out_dir=out, resume=True)
    with pytest.raises(ValueError, match="trained on scenario"):
        train_rl("four_agents", algo="ppo", timesteps=10, out_dir=out, resume=True)


def test_loaded_policy_refuses_another_scenario(ppo_run):
    policy = load_policy(ppo_run[0])
    with pytest.raises(ValueError, match="does not match the environment"):
        evaluate_policy(policy, make_scenario("single_obstacle", drag=2.0),
                        EvaluationConfig(episodes=1, view="gym"))


@pytest.mark.parametrize("kwargs, error, match", [
    ({"algo": "dqn"}, ValueError, "`algo` must be one of"),
    ({"mode": "both"}, ValueError, "`mode` must be one of"),
    ({"timesteps": 0}, ValueError, "`timesteps` must be an int >= 1"),
    ({"seed": -1}, ValueError, "`seed` must be an int >= 0"),
    ({"time_budget_s": 0}, ValueError, "time_budget_s"),
    ({"resume": True}, FileNotFoundError, "no run.json"),
])
def test_bad_training_arguments_raise(kwargs, error, match, tmp_path):
    with pytest.raises(error, match=match):
        train_rl("single_obstacle", **{"timesteps": 10, "out_dir": str(tmp_path), **kwargs})


@pytest.mark.parametrize("kwargs, match", [
    ({"gamma": 1.5}, "gamma"), ({"n_copies": 0}, "n_copies"),
    ({"train_steps_per_horizon": 0}, "train_steps_per_horizon"),
    ({"terminal_position_weight": -1.0}, "terminal_position_weight"),
    ({"random_failures": -1}, "random_failures"),
    ({"random_obstacles": 1.5}, "random_obstacles"),
    ({"sac_gradient_steps": 0}, "`sac_gradient_steps` must be -1 or an int >= 1, got 0"),
    ({"ppo_ent_coef": -0.01}, "ppo_ent_coef"),
])
def test_bad_rl_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RLConfig(**kwargs)


@pytest.mark.parametrize("steps", [1, -1, 4])
def test_sac_takes_the_configured_gradient_steps(steps):
    from planners.rl.train import _make_vec_env, _new_model

    config = RLConfig(n_copies=1, sac_gradient_steps=steps)
    venv = _make_vec_env(make_scenario("single_obstacle"), "sac", "shared", config)
    assert _new_model("sac", venv, config, seed=0).gradient_steps == steps


@pytest.mark.parametrize("coef", [0.0, 0.01])
def test_ppo_takes_the_configured_entropy_coefficient(coef):
    from planners.rl.train import _make_vec_env, _new_model

    config = RLConfig(n_copies=1, ppo_ent_coef=coef)
    venv = _make_vec_env(make_scenario("single_obstacle"), "ppo", "shared", config)
    assert _new_model("ppo", venv, config, seed=0).ent_coef == coef


def test_load_policy_refuses_a_directory_without_a_run(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run.json"):
        load_policy(tmp_path)
    (tmp_path / "run.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="`format` must be"):
        load_policy(tmp_path)


def test_central_sac_trains_and_evaluates(tmp_path):
    config = RLConfig(n_copies=2, sac_learning_starts=20, sac_batch_size=16, net_arch=(16, 16),
                      train_steps_per_horizon=20)
    run = train_rl("four_agents", algo="sac", mode="central", timesteps=60, seed=1,
                   out_dir=str(tmp_path), config=config, progress=False)
    assert run["total_timesteps"] >= 60 and run["mode"] == "central"
    policy = load_policy(tmp_path)
    assert policy.predict(np.zeros(104, np.float32))[0].shape == (8,)
    report = evaluate_policy(policy, policy.scenario, EvaluationConfig(episodes=1, view="gym"))
    assert report["episodes"][0]["reached_time"] == pytest.approx(10.0)


# ------------------------------------------------------------- CLI and compare
def test_compare_table_builds_from_saved_runs(ppo_run, tmp_path):
    from plan_helpers import cubic_plan

    from planners.cli import main
    from planners.plan import save_plan

    scenario = make_scenario("single_obstacle")
    save_plan(cubic_plan(scenario), str(tmp_path / "plan.npz"))
    out = tmp_path / "cmp"
    assert main(["compare", "--scenario", "single_obstacle", "--plan", str(tmp_path),
                 "--model", ppo_run[0], "--episodes", "2", "--out", str(out)]) == 0
    table = (out / "compare.md").read_text()
    assert "| cubic replay |" in table and "| PPO (shared) |" in table
    rows = json.loads((out / "compare.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["cubic replay", "cubic tracking", "PPO (shared)"]
    ppo = rows[2]
    assert ppo["compute_s"] == pytest.approx(ppo_run[1]["training_seconds"])
    assert ppo["seed"] == 3 and ppo["episodes"] == 2 and ppo["ms_per_step"] > 0
    assert rows[0]["collision_steps"] > 0  # the cubic flies straight through the obstacle
    assert (out / "compare.png").stat().st_size > 0
    assert main(["compare", "--scenario", "single_obstacle"]) == 2  # nothing to compare


def test_cli_train_rl_and_evaluate_model(tmp_path, capsys):
    from planners.cli import main

    out = str(tmp_path / "run")
    assert main(["train-rl", "--scenario", "single_obstacle", "--algo", "ppo", "--timesteps",
                 "64", "--out", out, "--no-progress", "--seed", "2", "--n-copies", "1",
                 "--random-goal-changes", "1", "--random-failures", "1"]) == 0
    assert "seed 2" in capsys.readouterr().out
    run = json.loads(open(os.path.join(out, "run.json")).read())
    random = {k: run["env_kwargs"][k] for k in ("random_obstacles", "random_goal_changes",
                                                 "random_failures")}
    assert random == {"random_obstacles": 0, "random_goal_changes": 1, "random_failures": 1}
    assert main(["train-rl", "--scenario", "single_obstacle", "--algo", "ppo", "--timesteps",
                 "64", "--out", out, "--no-progress", "--resume",
                 "--random-obstacles", "2"]) == 2  # a resumed run keeps its settings
    assert main(["evaluate", "--model", out, "--episodes", "1"]) == 0
    report = json.loads(open(os.path.join(out, "evaluation.json")).read())
    assert report["policy"] == "ppo-shared" and report["config"]["view"] == "gym"
    assert main(["evaluate", "--episodes", "1"]) == 2  # neither --plan nor --model


@pytest.mark.parametrize("example", ["train_ppo_shared.py", "train_central.py"])
def test_examples_run_in_quick_mode(example, tmp_path, capsys):
    import runpy

    path = os.path.join(os.path.dirname(__file__), "..", "..", "..", "examples", example)
    main = runpy.run_path(path, run_name="example")["main"]
    assert main(["--quick", "--out", str(tmp_path)]) == 0
    assert "success" in capsys.readouterr().out
    assert os.path.exists(tmp_path / "training_curve.png")


# ------------------------------------------- evaluation matches training
def test_evaluation_normalises_as_training_did(ppo_run):
    """The loaded policy acts on (obs - mean) / sqrt(var + eps), clipped, with the run's
    frozen statistics: the same network input as during training."""
    import pickle

    out, _ = ppo_run
    policy = load_policy(out)
    with open(os.path.join(out, "vecnormalize.pkl"), "rb") as f:
        norm = pickle.load(f)
    rms = norm.obs_rms
    assert not np.allclose(rms.mean, 0.0)  # training moved the statistics
    env = DroneSwarmEnv("single_obstacle")
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        joint = obs["drone_0"]
        x = np.clip((joint - rms.mean) / np.sqrt(rms.var + norm.epsilon), -norm.clip_obs,
                    norm.clip_obs).astype(np.float32)
        expected, _ = policy.model.predict(x[None], deterministic=True)
        np.testing.assert_allclose(policy.predict(joint)[0], expected[0], rtol=1e-6)
        obs = env.step(policy(obs))[0]


def test_evaluation_scales_actions_as_the_training_environment(ppo_run):
    """The dict call returns clip(predict) * max_acceleration: with a maximum of 2.5 the
    physical action is 2.5 times the network's, as the training adapter applies it."""
    policy = load_policy(ppo_run[0])
    policy.scenario = policy.scenario.replace(max_acceleration=2.5)
    env = DroneSwarmEnv(policy.scenario)
    obs, _ = env.reset(seed=1)
    a = policy.predict(obs["drone_0"])[0]
    np.testing.assert_allclose(policy(obs)["drone_0"], 2.5 * np.clip(a, -1, 1), rtol=1e-6)


def test_training_dt_and_evaluation_dt_give_the_network_the_same_observations(ppo_run):
    """Training steps T / 50, evaluation T / 200: the observation (time left as a fraction
    of T, positions, velocities) depends on the time reached, not on the step, so a held
    action gives equal observations at equal times (k = 0: RK4 is exact)."""
    _, run = ppo_run
    assert run["env_kwargs"]["dt"] == pytest.approx(10.0 / 50)
    assert EvaluationConfig().dt is None  # the environment's T / 200
    coarse, fine = DroneSwarmEnv("single_obstacle", dt=0.2), DroneSwarmEnv("single_obstacle")
    assert fine.dt == pytest.approx(10.0 / 200)
    coarse.reset(seed=0)
    fine.reset(seed=0)
    u = {"drone_0": np.array([0.3, -0.2], np.float32)}
    for _ in range(3):
        a = coarse.step(u)[0]["drone_0"]
        for _ in range(4):
            b = fine.step(u)[0]["drone_0"]
        np.testing.assert_allclose(a, b, atol=1e-6)
    assert a[6] == pytest.approx(1 - 0.6 / 10.0)
