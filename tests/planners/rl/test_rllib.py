"""The RLlib backend (extra `rllib`): the multi-agent env, training, loading, evaluation, CLI.

The tests that need Ray skip without the `rllib` extra; the run-kind detection and the
missing-extra message are checked on every install.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from planners.cli import main
from planners.rl.policy import require_run_extra, run_backend
from tsymp_env.builtins import make_scenario
from tsymp_env.env import DroneSwarmEnv


def _ray():
    return pytest.importorskip("ray", reason="needs the 'rllib' extra: pip install "
                                             "'tsymp[rllib]'")


def _fake_run(path, **fields) -> str:
    os.makedirs(path, exist_ok=True)
    with open(os.path.join(path, "run.json"), "w", encoding="utf-8") as f:
        json.dump({"format": "tsymp-rl-run", **fields}, f)
    return str(path)


# ------------------------------------------------------------- run kind, on every install
def test_run_backend_reads_run_json_and_defaults_to_sb3(tmp_path):
    assert run_backend(_fake_run(tmp_path / "a", backend="rllib")) == "rllib"
    assert run_backend(_fake_run(tmp_path / "b")) == "sb3"  # runs from before RLlib


def test_run_backend_refuses_unknown_backends_and_missing_runs(tmp_path):
    with pytest.raises(ValueError, match=r"`backend` must be one of \['rllib', 'sb3'\], "
                                         r"got 'jaxrl'"):
        run_backend(_fake_run(tmp_path / "a", backend="jaxrl"))
    with pytest.raises(FileNotFoundError, match="no run.json in"):
        run_backend(tmp_path)


def test_evaluate_names_the_rllib_extra_for_an_rllib_run_without_ray(tmp_path, monkeypatch,
                                                                     capsys):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # as on an install without the extra
    run = _fake_run(tmp_path / "run", backend="rllib")
    from planners.extras import MissingExtraError

    with pytest.raises(MissingExtraError, match=r"needs the 'rllib' extra \(ray is not "
                                                r"installed\): pip install 'tsymp\[rllib\]'"):
        require_run_extra(run)
    assert main(["evaluate", "--model", run]) == 2
    assert "pip install 'tsymp[rllib]'" in capsys.readouterr().err


def test_train_rl_refuses_rllib_options_with_sb3_and_sb3_options_with_rllib(tmp_path, capsys):
    assert main(["train-rl", "--scenario", "single_obstacle", "--algo", "ppo",
                 "--num-env-runners", "2", "--out", str(tmp_path)]) == 2
    assert "--num-env-runners, --num-learners and --address are options of --backend " \
           "rllib" in capsys.readouterr().err
    assert main(["train-rl", "--scenario", "single_obstacle", "--algo", "ppo", "--backend",
                 "rllib", "--mode", "central", "--out", str(tmp_path)]) == 2
    assert "--mode central and --resume are options of --backend sb3" in \
        capsys.readouterr().err
    assert not os.listdir(tmp_path)  # refused before anything is written


# ------------------------------------------------------------------- the multi-agent env
@pytest.mark.parametrize("seed", [0, 5])
def test_multi_agent_env_reproduces_the_pettingzoo_env_step_for_step(seed):
    _ray()
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    from planners.rl.multiagent import SwarmMultiAgentEnv

    kwargs = {"dt": 0.5, "start_jitter": 0.01, "action_noise": 0.05}
    env = SwarmMultiAgentEnv("four_agents", **kwargs)
    check_multiagent_environments(env)
    ref = DroneSwarmEnv("four_agents", **kwargs)
    obs, _ = env.reset(seed=seed)
    ref_obs, _ = ref.reset(seed=seed)
    a_max = env.scenario.max_acceleration
    rng = np.random.default_rng(seed)
    agents = ref.possible_agents
    for k in range(ref.max_steps):
        for a in agents:
            np.testing.assert_array_equal(obs[a], ref_obs[a])
        action = {a: rng.uniform(-1.3, 1.3, 2).astype(np.float32) for a in agents}
        obs, rewards, terminateds, truncateds, infos = env.step(action)
        ref_obs, ref_rewards, _, ref_trunc, _ = ref.step(
            {a: np.clip(action[a], -1, 1) * a_max for a in agents})
        assert rewards == ref_rewards
        last = k == ref.max_steps - 1
        assert terminateds == {**{a: last for a in agents}, "__all__": last}
        assert truncateds["__all__"] is False and not any(truncateds[a] for a in agents)
        assert all(ref_trunc.values()) is last
    assert set(infos["drone_0"]) == {"final_goal_distance", "collision_steps"}


def test_multi_agent_env_refuses_terminate_on_collision_and_missing_actions():
    _ray()
    from planners.rl.multiagent import SwarmMultiAgentEnv

    with pytest.raises(ValueError, match="needs on_collision='continue', got 'terminate'"):
        SwarmMultiAgentEnv("four_agents", on_collision="terminate")
    env = SwarmMultiAgentEnv("four_agents", dt=0.5)
    env.reset(seed=0)
    with pytest.raises(KeyError, match=r"missing \['drone_1', 'drone_2', 'drone_3'\]"):
        env.step({"drone_0": np.zeros(2, np.float32)})


def test_rllibs_own_parallel_pettingzoo_wrapper_runs_the_env():
    _ray()
    from planners.rl.multiagent import make_pettingzoo_env

    scenario = make_scenario("four_agents")
    env = make_pettingzoo_env({"scenario": scenario.to_dict(), "env_kwargs": {"dt": 0.5}})
    obs, _ = env.reset(seed=0)
    assert sorted(obs) == [f"drone_{i}" for i in range(4)]
    _, _, _, truncateds, _ = env.step({a: np.zeros(2, np.float32) for a in obs})
    assert truncateds["__all__"] is False


# --------------------------------------------------------- training, saving, evaluation
@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    _ray()
    from planners.rl.rllib import train_rllib
    from planners.rl.train import RLConfig

    out = str(tmp_path_factory.mktemp("rllib_ppo"))
    config = RLConfig(n_copies=2, ppo_n_steps=50, ppo_batch_size=100, ppo_epochs=1)
    run = train_rllib("single_obstacle", algo="ppo", timesteps=250, seed=1, out_dir=out,
                      config=config, num_cpus=2, num_env_runners=1, progress=False)
    return out, run


@pytest.mark.slow
def test_rllib_ppo_trains_saves_in_rllibs_format_and_records_the_run(ppo_run):
    out, run = ppo_run
    assert run["backend"] == "rllib" and run_backend(out) == "rllib"
    # 50 steps x 2 copies of the one drone per iteration: 3 iterations reach 250 drone-steps
    assert run["total_timesteps"] == 300 and run["segments"][0]["iterations"] == 3
    assert run["resources"]["num_env_runners"] == 1
    with open(os.path.join(out, "checkpoint", "rllib_checkpoint.json"), encoding="utf-8") as f:
        assert json.load(f)["ray_version"] == run["versions"]["ray"]
    assert os.path.isdir(os.path.join(out, "checkpoint", "learner_group", "learner",
                                      "rl_module", "shared"))
    with open(os.path.join(out, "progress.csv"), encoding="utf-8") as f:
        rows = f.read().splitlines()
    assert rows[0].split(",") == ["iteration", "timesteps", "seconds", "episode_return_mean"]
    assert [int(r.split(",")[1]) for r in rows[1:]] == [100, 200, 300]


@pytest.mark.slow
def test_rllib_run_loads_as_a_policy_whose_actions_are_the_modules_means(ppo_run,
                                                                         monkeypatch):
    import torch

    from planners.rl.policy import load_policy
    from planners.rl.rllib_policy import RLlibPolicy

    out, _ = ppo_run
    policy = load_policy(out)
    assert isinstance(policy, RLlibPolicy) and policy.label == "PPO (RLlib, shared)"
    obs = np.random.default_rng(0).uniform(-1, 1, (3, 26)).astype(np.float32)
    action, _ = policy.predict(obs)
    logits = policy.module.forward_inference({"obs": torch.from_numpy(obs)})
    mean = logits["action_dist_inputs"][:, :2].detach().numpy()  # DiagGaussian: mean, log std
    np.testing.assert_allclose(action, np.clip(mean, -1, 1), rtol=1e-6)
    np.testing.assert_allclose(policy.predict(obs[0])[0], action[0], rtol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(26,\) or \(batch, 26\)"):
        policy.predict(np.zeros(5, np.float32))
    monkeypatch.chdir(os.path.dirname(out))  # a run named by a relative path loads too
    np.testing.assert_array_equal(load_policy(os.path.basename(out)).predict(obs)[0], action)


@pytest.mark.slow
def test_rllib_run_is_evaluated_and_compared_through_the_cli(ppo_run, tmp_path, capsys):
    out, _ = ppo_run
    assert main(["evaluate", "--model", out, "--episodes", "2",
                 "--out", str(tmp_path / "eval")]) == 0
    with open(tmp_path / "eval" / "evaluation.json", encoding="utf-8") as f:
        report = json.load(f)
    assert report["aggregate"]["episodes"] == 2
    assert main(["compare", "--scenario", "single_obstacle", "--model", out, "--episodes",
                 "2", "--out", str(tmp_path / "cmp")]) == 0
    with open(tmp_path / "cmp" / "compare.json", encoding="utf-8") as f:
        rows = json.load(f)["rows"]
    assert [r["method"] for r in rows] == ["PPO (RLlib, shared)"]
    assert rows[0]["timesteps"] == 300
    # the same evaluation code path: the CLI's numbers are evaluate_policy's
    assert rows[0]["success_rate"] == report["aggregate"]["success_rate"]
    assert rows[0]["cost"] == pytest.approx(report["aggregate"]["cost_control"]["mean"])


@pytest.mark.slow
def test_rllib_sac_trains_a_shared_policy_and_loads(tmp_path):
    _ray()
    from planners.rl.policy import load_policy
    from planners.rl.rllib import train_rllib
    from planners.rl.train import RLConfig

    config = RLConfig(n_copies=1, sac_batch_size=32, sac_learning_starts=50)
    run = train_rllib("single_obstacle", algo="sac", timesteps=150, seed=0,
                      out_dir=tmp_path, config=config, num_cpus=2, progress=False)
    assert run["algo"] == "sac" and run["total_timesteps"] >= 150
    action, _ = load_policy(tmp_path).predict(np.zeros(26, np.float32))
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)


@pytest.mark.parametrize("coef", [0.0, 0.01])
def test_rllib_ppo_takes_the_configured_entropy_coefficient(coef):
    _ray()
    from planners.rl.rllib import algorithm_config
    from planners.rl.train import RLConfig

    config = algorithm_config(make_scenario("single_obstacle"), "ppo",
                              RLConfig(ppo_ent_coef=coef), seed=0)
    assert config.entropy_coeff == coef
