"""DroneSwarmGymEnv: Gymnasium and SB3 checkers with warnings as errors; the joint view."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from needs import needs_extra

from tsymp_env import ENV_ID, DroneSwarmEnv, make_scenario
from tsymp_env.gym_env import DroneSwarmGymEnv

# A maximum acceleration other than 1, so that a missing or inverted factor shows.
FOUR_FAST = make_scenario("four_agents", max_acceleration=2.5)


@pytest.fixture(autouse=True)
def _warnings_are_errors():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.mark.parametrize(("scenario", "kwargs"), [
    ("four_agents", {"action_noise": 0.1, "start_jitter": 0.01}),
    ("swarm3d", {"on_collision": "terminate"}),
])
def test_gymnasium_check_env(scenario, kwargs):
    env = gymnasium.make(ENV_ID, scenario=scenario, max_steps=20, **kwargs)
    check_env(env.unwrapped)  # includes the render check for both render modes
    env.close()


@pytest.mark.parametrize("scenario", ["maze", "room_swap"])
def test_sb3_check_env(scenario):
    sb3_check_env = needs_extra("stable_baselines3.common.env_checker", "rl").check_env
    sb3_check_env(DroneSwarmGymEnv(scenario, max_steps=20, action_noise=0.05), warn=True)


def test_joint_view_matches_the_parallel_env():
    gym_env = DroneSwarmGymEnv(FOUR_FAST, max_steps=6, action_noise=0.2, start_jitter=0.01)
    par = DroneSwarmEnv(FOUR_FAST, max_steps=6, action_noise=0.2, start_jitter=0.01)
    obs, info = gym_env.reset(seed=5)
    pobs, _ = par.reset(seed=5)
    np.testing.assert_array_equal(obs, np.concatenate([pobs[a] for a in par.possible_agents]))
    assert gym_env.action_space.shape == (8,) and gym_env.observation_space.shape == (4 * 26,)
    rng = np.random.default_rng(0)
    done = False
    while not done:
        a = rng.uniform(-1.5, 1.5, 8).astype(np.float32)  # out of range: clipped
        obs, reward, terminated, truncated, info = gym_env.step(a)
        u = np.clip(a, -1, 1).reshape(4, 2) * 2.5
        pobs, pr, *_ = par.step({n: u[i] for i, n in enumerate(par.possible_agents)})
        np.testing.assert_allclose(obs, np.concatenate([pobs[n] for n in par.possible_agents]),
                                   atol=1e-6)
        assert isinstance(reward, float) and reward == pytest.approx(sum(pr.values()), rel=1e-6)
        done = terminated or truncated
    assert truncated and not terminated
    assert info["running_cost"] == pytest.approx(par.running_cost, rel=1e-6)
    np.testing.assert_allclose(gym_env.state(), par.state(), atol=1e-6)


def test_gym_action_is_the_acceleration_over_its_maximum():
    """0.4 of a maximum of 2.5 moves the drones as a physical 1.0 does: v = 1.0 t (k = 0)."""
    gym_env = DroneSwarmGymEnv(FOUR_FAST, max_steps=5)
    par = DroneSwarmEnv(FOUR_FAST, max_steps=5)
    gym_env.reset(seed=0)
    par.reset(seed=0)
    for _ in range(5):
        gym_env.step(np.full(8, 0.4, np.float32))
        par.step({n: np.ones(2, np.float32) for n in par.possible_agents})
    np.testing.assert_allclose(gym_env.state(), par.state(), atol=1e-6)
    np.testing.assert_allclose(par.velocities, 5 * par.dt * np.ones((4, 2)), rtol=1e-5)


def test_gym_terminates_when_every_drone_has_crashed():
    env = DroneSwarmGymEnv("single_obstacle", on_collision="terminate")
    env.reset(seed=0)
    terminated = False
    for _ in range(60):
        _, _, terminated, truncated, info = env.step(np.array([-1.0, 1.0], np.float32))
        if terminated:
            break
    assert terminated and not truncated and not info["alive"].any()
    with pytest.raises(RuntimeError, match=r"after the episode ended"):
        env.step(np.zeros(2, np.float32))


@pytest.mark.parametrize(("action", "match"), [
    (np.zeros(3), r"`action` must have shape \(2,\), got shape \(3,\)"),
    (np.array([np.nan, 0.0]), r"`action` must be finite, got nan at index 0 \(drone_0\)"),
    ("up", r"`action` must be numeric of shape \(2,\)"),
])
def test_gym_bad_actions(action, match):
    env = DroneSwarmGymEnv("single_obstacle")
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
