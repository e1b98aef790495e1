"""EvaluationConfig's environment settings are EnvOptions, validated by EnvOptions."""

import numpy as np
import pytest

from planners.evaluation.rollout import EvaluationConfig, make_env
from tsymp_env.builtins import make_scenario
from tsymp_env.options import EnvOptions


def test_env_settings_become_the_environment_options():
    config = EvaluationConfig(episodes=np.int64(2), action_noise=0, wind=[1, -2], dt=0.25,
                              n_substeps=2, start_jitter=0.01)
    assert config.episodes == 2 and type(config.episodes) is int
    assert config.wind == (1.0, -2.0) and config.action_noise == 0.0
    expected = EnvOptions(action_noise=0.0, wind=(1.0, -2.0), dt=0.25, n_substeps=2,
                          start_jitter=0.01)
    assert config.env_options() == expected
    scenario = make_scenario("single_obstacle")
    for view in ("parallel", "gym"):
        env = make_env(scenario, EvaluationConfig(view=view, dt=0.25, wind=(1, -2)),
                       render_mode="rgb_array")
        assert env.options == EnvOptions(dt=0.25, wind=(1.0, -2.0), render_mode="rgb_array")


def test_defaults_are_the_environment_defaults():
    config, env = EvaluationConfig(), EnvOptions()
    assert (config.dt, config.n_substeps, config.action_noise, config.wind,
            config.start_jitter) == (env.dt, env.n_substeps, env.action_noise, env.wind,
                                     env.start_jitter)


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"seed": True}, TypeError, r"`seed` must be an int >= 0, got True"),
    ({"dt": 0.0}, ValueError, r"`dt` must be a finite number > 0.0"),
    ({"n_substeps": 0}, ValueError, r"`n_substeps` must be an int >= 1"),
    ({"action_noise": True}, TypeError, r"`action_noise` must be a number, got True"),
    ({"wind": "east"}, ValueError, r"`wind` must be a numeric vector of shape \(dim,\)"),
])
def test_bad_env_settings_raise(kwargs, error, match):
    with pytest.raises(error, match=match):
        EvaluationConfig(**kwargs)
