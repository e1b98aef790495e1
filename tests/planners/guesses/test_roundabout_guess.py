"""The roundabout initial guess (planners.guesses) and the network fitted to it."""

import jax
import numpy as np
import pytest

from planners.guesses.paths import hermite_paths, right_normals, roundabout_paths
from planners.problem import ControlProblem
from planners.tsympocnet.init_fit import roundabout_init_params
from planners.tsympocnet.latent import solve_latent
from planners.tsympocnet.loss import tsympocnet_model
from planners.tsympocnet.presets import preset
from tsymp_env.builtins import make_scenario


def _ends(scenario):
    return (scenario.starts, scenario.goals, scenario.start_velocities,
            scenario.goal_velocities)


def test_hermite_paths_meet_the_boundary_states_and_their_velocities_are_derivatives():
    rng = np.random.default_rng(0)
    w0, wT, v0, vT = (rng.normal(size=(3, 2)) for _ in range(4))
    tau = np.linspace(0.0, 1.0, 2001)
    w, v = hermite_paths(w0, wT, v0, vT, 10.0, tau)
    np.testing.assert_allclose(w[0], w0, atol=1e-12)
    np.testing.assert_allclose(w[-1], wT, atol=1e-12)
    np.testing.assert_allclose(v[0], v0, atol=1e-12)
    np.testing.assert_allclose(v[-1], vT, atol=1e-12)
    np.testing.assert_allclose(np.gradient(w, tau * 10.0, axis=0)[1:-1], v[1:-1], atol=1e-5)


def test_roundabout_turns_every_drone_to_its_right_and_keeps_the_ends():
    s = make_scenario("room_swap", n_agents=8)
    tau = np.linspace(0.0, 1.0, 401)
    w, v = roundabout_paths(*_ends(s), s.horizon, tau, amplitude=0.25)
    w_line, _ = hermite_paths(*_ends(s), s.horizon, tau)
    np.testing.assert_allclose(w[[0, -1]], w_line[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.gradient(w, tau * s.horizon, axis=0)[1:-1], v[1:-1],
                               atol=1e-4)
    delta = s.goals - s.starts
    offset = w[200] - w_line[200]  # the middle of the flight: offset 0.25 |delta| to the right
    cross = delta[:, 0] * offset[:, 1] - delta[:, 1] * offset[:, 0]
    assert np.all(cross < 0)  # to the right of the direction of flight
    np.testing.assert_allclose(np.linalg.norm(offset, axis=-1),
                               0.25 * np.linalg.norm(delta, axis=-1), rtol=1e-12)
    np.testing.assert_allclose(roundabout_paths(*_ends(s), s.horizon, tau, 0.0)[0], w_line)


def test_right_normals_are_unit_and_orthogonal_in_3d_including_vertical_moves():
    delta = np.array([[1.0, 2.0, 0.5], [0.0, 0.0, 3.0], [0.0, 0.0, 0.0]])
    n = right_normals(delta)
    np.testing.assert_allclose(np.linalg.norm(n[:2], axis=-1), 1.0)
    np.testing.assert_allclose(np.sum(n * delta, axis=-1), 0.0, atol=1e-12)
    np.testing.assert_array_equal(n[2], 0.0)


def test_bad_amplitude_is_rejected():
    s = make_scenario("room_swap", n_agents=8)
    with pytest.raises(ValueError, match="amplitude.*-0.1"):
        roundabout_paths(*_ends(s), s.horizon, np.linspace(0, 1, 5), amplitude=-0.1)


def test_network_fitted_to_the_roundabout_follows_it():
    s = make_scenario("room_swap", n_agents=4)
    problem = ControlProblem.from_scenario(s)
    cfg = preset("fast").replace(initial_guess="roundabout")
    model = tsympocnet_model(problem, cfg)
    params = roundabout_init_params(problem, cfg, model, key=jax.random.PRNGKey(0), steps=1500)
    t = np.linspace(0.0, s.horizon, 101)
    x = np.asarray(model.trajectory(params, solve_latent(problem, cfg.latent_grid), t)[0])
    w_fit = x[:, :8].reshape(101, 4, 2)
    w_guess, _ = roundabout_paths(*_ends(s), s.horizon, t / s.horizon)
    w_line, _ = hermite_paths(*_ends(s), s.horizon, t / s.horizon)
    err = np.abs(w_fit - w_guess).max()
    assert err < 0.1 * np.abs(w_guess - w_line).max()  # much closer to the guess than the line
