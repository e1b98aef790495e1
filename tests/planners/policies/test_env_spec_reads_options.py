"""Policies adopt the environment's step and substeps from its options, through any view."""

import pytest

from planners.policies.observation import env_spec
from tsymp_env import DroneSwarmEnv, DroneSwarmGymEnv


@pytest.mark.parametrize("n_substeps", [1, 3])
def test_env_spec_reads_dt_and_substeps_of_every_view(n_substeps):
    for env in (DroneSwarmEnv("single_obstacle", dt=0.25, n_substeps=n_substeps),
                DroneSwarmGymEnv("single_obstacle", dt=0.25, n_substeps=n_substeps)):
        spec = env_spec(env)
        assert (spec.dt, spec.n_substeps) == (0.25, n_substeps)
        assert spec.n_steps == round(spec.scenario.horizon / 0.25)
