"""`EnvOptions` is the one declaration of the environment's settings, read by every view."""

import dataclasses
import pickle

import numpy as np
import pytest

from tsymp_env import BatchedDroneSwarm, DroneSwarmEnv, DroneSwarmGymEnv, make_scenario
from tsymp_env.core import SwarmCore
from tsymp_env.options import EnvOptions, resolve_options, steps_to_horizon


def test_defaults_and_normalisation():
    o = EnvOptions(dt=np.float32(0.25), n_substeps=np.int64(2), action_noise=0, wind=[1, 2],
                   neighbours=np.int32(3), max_steps=np.int64(7))
    assert o.dt == 0.25 and type(o.dt) is float
    assert type(o.n_substeps) is int and type(o.neighbours) is int and type(o.max_steps) is int
    assert o.action_noise == 0.0 and type(o.action_noise) is float
    assert o.wind == (1.0, 2.0)
    d = EnvOptions()
    assert (d.dt, d.max_steps, d.wind, d.render_mode) == (None, None, None, None)
    assert not d.terminate_on_collision
    assert EnvOptions(on_collision="terminate").terminate_on_collision
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.dt = 0.1  # type: ignore[misc]


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"dt": 0.0}, ValueError, r"^`dt` must be a finite number > 0.0, got 0.0$"),
    ({"dt": float("inf")}, ValueError, r"`dt` must be a finite number > 0.0, got inf"),
    ({"n_substeps": 1.0}, TypeError, r"`n_substeps` must be an int >= 1, got 1.0"),
    ({"render_mode": "ansi"}, ValueError,
     r"`render_mode` must be None or one of \['human', 'rgb_array'\], got 'ansi'"),
    ({"on_collision": None}, ValueError, r"`on_collision` must be one of"),
    ({"wind": 0.5}, ValueError, r"`wind` must be a finite vector of shape \(dim,\), got 0.5"),
    ({"wind": [[1.0, 2.0]]}, ValueError, r"`wind` must be a finite vector"),
    ({"wind": [1.0, float("nan")]}, ValueError, r"`wind` must be a finite vector"),
    ({"neighbours": True}, TypeError, r"`neighbours` must be an int >= 0, got True"),
    ({"max_steps": "10"}, TypeError, r"`max_steps` must be an int >= 1, got '10'"),
    ({"collision_penalty": "big"}, TypeError, r"`collision_penalty` must be a number"),
    ({"terminal_velocity_weight": -0.5}, ValueError,
     r"`terminal_velocity_weight` must be a finite number >= 0.0, got -0.5"),
])
def test_bad_options_raise(kwargs, error, match):
    with pytest.raises(error, match=match):
        EnvOptions(**kwargs)


def test_resolve_options():
    base = EnvOptions(dt=0.1, action_noise=0.2)
    assert resolve_options() == EnvOptions()
    assert resolve_options(base) is base
    assert resolve_options(base, dt=0.2) == EnvOptions(dt=0.2, action_noise=0.2)
    with pytest.raises(TypeError, match=r"unknown environment option\(s\) \['agents', 'dtt'\]"):
        resolve_options(dtt=0.1, agents=3)
    with pytest.raises(TypeError, match=r"`options` must be an EnvOptions or None, got \{"):
        resolve_options({"dt": 0.1})
    with pytest.raises(ValueError, match=r"`dt` must be a finite number > 0.0"):
        resolve_options(base, dt=-1.0)  # overrides are validated too


def test_scenario_bound_values():
    o = EnvOptions()
    assert o.step_length(10.0) == 10.0 / 200 and o.episode_steps(10.0) == 200
    assert EnvOptions(dt=0.5).episode_steps(10.0) == 20
    assert EnvOptions(dt=0.5, max_steps=3).episode_steps(10.0) == 3
    np.testing.assert_array_equal(o.wind_vector(3), np.zeros(3))
    np.testing.assert_array_equal(EnvOptions(wind=(1, 2)).wind_vector(2), [1.0, 2.0])
    with pytest.raises(ValueError, match=r"`wind` must be a finite vector of shape \(3,\), "
                                         r"got \[1.0, 2.0\]"):
        EnvOptions(wind=(1, 2)).wind_vector(3)
    with pytest.raises(ValueError, match=r"`dt` must divide the horizon T = 10.0"):
        EnvOptions(dt=0.3).step_length(10.0)
    with pytest.raises(ValueError, match=r"`dt` must divide the horizon"):
        steps_to_horizon(1.0, 2.0)


def test_core_checks_its_arguments():
    s = make_scenario("single_obstacle")
    with pytest.raises(TypeError, match=r"`scenario` must be a Scenario, got 'maze'"):
        SwarmCore(scenario="maze")
    with pytest.raises(TypeError, match=r"`options` must be an EnvOptions, got \{\}"):
        SwarmCore(scenario=s, options={})
    with pytest.raises(ValueError, match=r"`wind` must be a finite vector of shape \(2,\)"):
        SwarmCore.from_scenario(s, wind=(1.0, 2.0, 3.0))
    core = SwarmCore.from_scenario(s, EnvOptions(dt=s.horizon / 50), max_steps=20)
    assert (core.dt, core.n_steps, core.max_steps) == (s.horizon / 50, 50, 20)


def _rollout(env, steps=15):
    obs, _ = env.reset(seed=3)
    total = []
    for k in range(steps):
        actions = {a: np.full(env.scenario.dim, 0.3 * (-1) ** k) for a in env.agents}
        obs, rewards, _, _, _ = env.step(actions)
        total.append([rewards[a] for a in sorted(rewards)])
    return np.array(total), env.state()


def test_options_object_and_keywords_build_the_same_env():
    kwargs = {"dt": 0.1, "action_noise": 0.05, "wind": [0.1, -0.2], "start_jitter": 0.01,
              "control_weight": 2.0, "terminal_position_weight": 3.0, "max_steps": 15}
    by_kwargs = DroneSwarmEnv("room_swap", **kwargs)
    by_options = DroneSwarmEnv("room_swap", options=EnvOptions(**kwargs))
    mixed = DroneSwarmEnv("room_swap", options=EnvOptions(dt=0.2, **{k: v for k, v in
                                                                      kwargs.items()
                                                                      if k != "dt"}), dt=0.1)
    assert by_kwargs.options == by_options.options == mixed.options
    r1, s1 = _rollout(by_kwargs)
    r2, s2 = _rollout(by_options)
    r3, s3 = _rollout(mixed)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(r1, r3)
    np.testing.assert_array_equal(s1, s3)
    # and the options do matter: another weight changes the rewards
    other = DroneSwarmEnv("room_swap", **{**kwargs, "control_weight": 1.0})
    assert not np.array_equal(_rollout(other)[0], r1)


def test_pickle_round_trip_keeps_the_options():
    env = DroneSwarmEnv("room_swap", dt=0.1, wind=[0.1, 0.0], neighbours=2, max_steps=15)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.options == env.options and clone.max_steps == 15
    np.testing.assert_array_equal(_rollout(clone)[0], _rollout(env)[0])


def test_every_view_reads_the_same_options():
    options = EnvOptions(dt=0.1, neighbours=2, max_steps=9, action_noise=0.1)
    gym_env = DroneSwarmGymEnv("room_swap", options=options)
    batch = BatchedDroneSwarm("room_swap", n_envs=2, options=options)
    assert gym_env.options is options and batch.options is options
    assert gym_env.env.options is options and batch.core.options is options
    assert (gym_env.dt, batch.dt, batch.max_steps, gym_env.env.max_steps) == (0.1, 0.1, 9, 9)
    assert batch.core.obs_dim == gym_env.env.observation_space("drone_0").shape[0]
    with pytest.raises(TypeError, match=r"unknown environment option\(s\) \['n_agents'\]"):
        DroneSwarmGymEnv("room_swap", n_agents=3)
    with pytest.raises(TypeError, match=r"unknown environment option"):
        BatchedDroneSwarm("room_swap", n_envs=2, speed=3)
